"""The wire layout of the DBC and its fingerprint: what the code was built for, checked at start.

A DBC whose names match but whose layout differs (a signal of 12 bits instead of 16, another
scale, another identifier) would be decoded into wrong values without a single receive failure.
So the layout the code was built for is kept as data, ``pneusus_hil/data/wire_layout.json``
(generated from ``dbc/pneusus.dbc`` by ``python -m pneusus_hil.can.wire_layout --write``; a test
keeps the two equal), and every process that loads a DBC compares the DBC's layout with it and
refuses to start on the first difference, which the message names.

The layout of a message: identifier, extended flag, length, and for every signal its start bit,
length, byte order, sign, scale, offset and range. Its fingerprint is the first 32 bits of the
SHA-256 of the canonical JSON of the layout of every message; processes send it in the
``WireLayout`` frame so that two nodes on one bus can check each other.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from pneusus_hil.data import data_path

Layout = dict[str, dict[str, Any]]

EXPECTED_LAYOUT_PATH = data_path("wire_layout.json")
_SIGNAL_FIELDS = ("start", "length", "byte_order", "is_signed", "scale", "offset", "minimum",
                  "maximum")


def layout_of(database: Database) -> Layout:
    """The wire layout of every message of ``database``, by message name (JSON-ready)."""
    layout: Layout = {}
    for message in sorted(database.messages, key=lambda item: item.name):
        signals = {
            signal.name: {name: getattr(signal, name) for name in _SIGNAL_FIELDS}
            for signal in sorted(message.signals, key=lambda item: item.name)
        }
        layout[message.name] = {
            "frame_id": message.frame_id,
            "is_extended_frame": message.is_extended_frame,
            "length": message.length,
            "signals": signals,
        }
    return layout


def fingerprint(layout: Mapping[str, Any]) -> int:
    """The 32-bit fingerprint of ``layout`` (first four bytes of the SHA-256 of its canonical
    JSON, big-endian)."""
    canonical = json.dumps(layout, sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(canonical.encode()).digest()[:4], "big")


def expected_layout() -> Layout:
    """The layout this code was built for."""
    return json.loads(EXPECTED_LAYOUT_PATH.read_text())


def first_difference(expected: Mapping[str, Any], actual: Mapping[str, Any]) -> str | None:
    """A sentence naming the first difference of ``actual`` from ``expected`` (``None``: equal)."""
    for name in sorted(set(expected) | set(actual)):
        if name not in actual:
            return f"message {name} is missing"
        if name not in expected:
            return f"message {name} is not one pneusus-hil knows"
        want, have = expected[name], actual[name]
        for key in ("frame_id", "is_extended_frame", "length"):
            if want[key] != have[key]:
                return (f"message {name}: {key} is {_shown(key, have[key])}, built for "
                        f"{_shown(key, want[key])}")
        for signal in sorted(set(want["signals"]) | set(have["signals"])):
            if signal not in have["signals"]:
                return f"message {name}: signal {signal} is missing"
            if signal not in want["signals"]:
                return f"message {name}: signal {signal} is not one pneusus-hil knows"
            for key in _SIGNAL_FIELDS:
                built, found = want["signals"][signal][key], have["signals"][signal][key]
                if built != found:
                    return (f"message {name}: signal {signal}: {key} is {found!r}, built for "
                            f"{built!r}")
    return None


def _shown(key: str, value: Any) -> str:
    return f"0x{value:X}" if key == "frame_id" else repr(value)


def main(argv: list[str] | None = None) -> int:
    """``python -m pneusus_hil.can.wire_layout [--write] [DBC]``: print or store the layout."""
    import cantools

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("dbc", nargs="?", default=str(data_path("pneusus.dbc")))
    parser.add_argument("--write", action="store_true",
                        help="store it as the layout the code is built for "
                        f"({EXPECTED_LAYOUT_PATH})")
    arguments = parser.parse_args(argv)
    database = cantools.database.load_file(arguments.dbc, database_format="dbc", strict=True)
    layout = layout_of(database)
    text = json.dumps(layout, indent=1, sort_keys=True) + "\n"
    if arguments.write:
        Path(EXPECTED_LAYOUT_PATH).write_text(text)
        print(f"wrote {EXPECTED_LAYOUT_PATH}, fingerprint 0x{fingerprint(layout):08X}")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
