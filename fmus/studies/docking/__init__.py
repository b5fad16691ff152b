"""flexrobot.studies.docking."""
