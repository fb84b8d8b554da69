"""pneusus-hil: the CAN-bus HIL controller service of a pneumatic active suspension."""

from pneusus_hil import native as _native

_native.install()  # before any compiled module loads: stale builds never run
