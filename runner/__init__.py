"""flexrobot.runner: generic SSP-driven fixed-step co-simulation master (knows nothing of robotics)."""
