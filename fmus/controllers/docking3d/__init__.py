"""flexrobot.controllers.docking3d."""
