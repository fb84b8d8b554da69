"""The plant emulator: the quarter car, its bellow and sensors, stepped on a virtual bus."""

import pneusus_hil.native  # noqa: F401  (its package decides first whether compiled modules run)
