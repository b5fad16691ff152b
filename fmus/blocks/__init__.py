"""flexrobot.blocks."""
