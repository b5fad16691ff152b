"""flexrobot.plant."""
