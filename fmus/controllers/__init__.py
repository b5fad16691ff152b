"""flexrobot.controllers."""
