"""flexrobot.numerics."""
