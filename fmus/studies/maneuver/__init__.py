"""flexrobot.studies.maneuver."""
