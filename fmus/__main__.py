"""``python -m flexrobot``: the ``flexrobot`` command line."""

from flexrobot.cli import console

console()
