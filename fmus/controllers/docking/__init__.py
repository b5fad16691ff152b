"""flexrobot.controllers.docking."""
