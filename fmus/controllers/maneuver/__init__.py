"""flexrobot.controllers.maneuver."""
