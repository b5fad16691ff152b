"""flexrobot.studies.docking3d."""
