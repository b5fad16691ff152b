"""flexrobot.robot."""
