"""``python -m plant_emulator``: the plant emulator's command line (see :mod:`plant_emulator.cli`)."""

import sys

from .cli import main

sys.exit(main())
