"""One controller numbering everywhere: the registry's order, the CAN frame enum and the DBC.

The registry lists the controllers in the order of their wire value, ``ControllerSelection``
carries that value under the same name, and both value tables of the DBC (the command's and the
supervisor request's) say the same, within the signals' ranges.
"""

from __future__ import annotations

from pathlib import Path

import cantools

from pneusus_hil.can.codec import DEFAULT_DBC_PATH
from pneusus_hil.can.frames import ControllerSelection
from pneusus_hil.control.registry import CONTROLLER_NAMES

CONTROLLER_SIGNALS = (
    ("ValveCommand", "CommandController"),
    ("SupervisorRequest", "RequestController"),
)


def _value_table(path: Path, message: str, signal: str) -> tuple[dict[int, str], float, float]:
    database = cantools.database.load_file(path, strict=True)
    found = database.get_message_by_name(message).get_signal_by_name(signal)
    return {int(k): str(v) for k, v in found.choices.items()}, found.minimum, found.maximum


def test_registry_order_is_the_frame_enum() -> None:
    assert [member.config_name for member in sorted(ControllerSelection)] == list(CONTROLLER_NAMES)
    assert [int(member) for member in sorted(ControllerSelection)] == list(
        range(len(CONTROLLER_NAMES))
    )


def test_both_dbc_value_tables_are_the_frame_enum_within_range() -> None:
    expected = {int(member): member.config_name for member in ControllerSelection}
    for message, signal in CONTROLLER_SIGNALS:
        table, low, high = _value_table(DEFAULT_DBC_PATH, message, signal)
        assert table == expected, (message, signal)
        assert low <= min(table) and max(table) <= high, (message, signal, low, high)


def test_the_new_road_controllers_have_their_agreed_numbers() -> None:
    assert ControllerSelection.from_config_name("skyhook") == 6
    assert ControllerSelection.from_config_name("lqr") == 7
