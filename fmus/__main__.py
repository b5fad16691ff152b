"""``python -m flexrobot``: the ``flexrobot`` command line."""

import sys

from flexrobot.cli import main

sys.exit(main())
