"""``python -m pneusus_hil.cli``: the same as the ``pneusus-hil`` command."""

import sys

from pneusus_hil.cli import main

sys.exit(main())
