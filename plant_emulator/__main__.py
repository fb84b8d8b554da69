"""``python -m plant_emulator``: the same as the ``pneusus-emulator`` command."""

import sys

from plant_emulator.cli import main

sys.exit(main())
