"""State machine: every state x every event combination, table-driven, and the sequences.

The exhaustive test enumerates all 2^6 combinations of the six event fields, with and without
``auto_engage``, from each of the four states (512 cases). Each combination falls into one
row of ``TRANSITIONS``, written out by hand from the specification (issue 4), keyed by
(state, inputs good, controller output finite, engagement wanted).
"""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from pneusus_hil.can.frames import FaultFlag
from pneusus_hil.daemon.state_machine import (
    DaemonState,
    Decision,
    PeriodEvents,
    StateMachine,
    StateMachineSettings,
)

INIT, STANDBY, ACTIVE, SAFE = (
    DaemonState.INIT,
    DaemonState.STANDBY,
    DaemonState.ACTIVE,
    DaemonState.SAFE,
)
GOOD = PeriodEvents(inputs_valid=True)
GOOD_ENABLED = PeriodEvents(inputs_valid=True, enable_requested=True)
STALE = PeriodEvents(inputs_valid=True, enable_requested=True, inputs_fresh=False)
INVALID = PeriodEvents(inputs_valid=False, enable_requested=True)

# (state, inputs good, output finite, engagement wanted) -> (next state, reset controller)
TRANSITIONS: dict[tuple[DaemonState, bool, bool, bool], tuple[DaemonState, bool]] = {
    (INIT, False, False, False): (INIT, False),
    (INIT, False, False, True): (INIT, False),
    (INIT, False, True, False): (INIT, False),
    (INIT, False, True, True): (INIT, False),
    (INIT, True, False, False): (STANDBY, False),
    (INIT, True, False, True): (STANDBY, False),
    (INIT, True, True, False): (STANDBY, False),
    (INIT, True, True, True): (STANDBY, False),
    (STANDBY, False, False, False): (SAFE, False),
    (STANDBY, False, False, True): (SAFE, False),
    (STANDBY, False, True, False): (SAFE, False),
    (STANDBY, False, True, True): (SAFE, False),
    (STANDBY, True, False, False): (STANDBY, False),
    (STANDBY, True, False, True): (ACTIVE, True),  # output flag ignored: controller not running
    (STANDBY, True, True, False): (STANDBY, False),
    (STANDBY, True, True, True): (ACTIVE, True),
    (ACTIVE, False, False, False): (SAFE, False),
    (ACTIVE, False, False, True): (SAFE, False),
    (ACTIVE, False, True, False): (SAFE, False),  # a fault wins over the disable request
    (ACTIVE, False, True, True): (SAFE, False),
    (ACTIVE, True, False, False): (SAFE, False),
    (ACTIVE, True, False, True): (SAFE, False),
    (ACTIVE, True, True, False): (STANDBY, False),
    (ACTIVE, True, True, True): (ACTIVE, False),
    (SAFE, False, False, False): (SAFE, False),
    (SAFE, False, False, True): (SAFE, False),
    (SAFE, False, True, False): (SAFE, False),
    (SAFE, False, True, True): (SAFE, False),
    (SAFE, True, False, False): (STANDBY, False),
    (SAFE, True, False, True): (STANDBY, False),  # never straight back to ACTIVE
    (SAFE, True, True, False): (STANDBY, False),
    (SAFE, True, True, True): (STANDBY, False),
}

FIELDS = (
    "inputs_valid",
    "enable_requested",
    "inputs_fresh",
    "disable_requested",
    "controller_output_finite",
)


def _all_events() -> list[PeriodEvents]:
    return [
        PeriodEvents(**dict(zip(FIELDS, values, strict=True)))
        for values in itertools.product((False, True), repeat=len(FIELDS))
    ]


def _machine_in(state: DaemonState, auto_engage: bool) -> StateMachine:
    """A machine (recovery after one good period) driven into ``state`` by real events."""
    machine = StateMachine(StateMachineSettings(auto_engage, valid_periods_to_recover=1))
    script = {
        INIT: [],
        STANDBY: [PeriodEvents(inputs_valid=True, disable_requested=True)],
        ACTIVE: [GOOD, GOOD_ENABLED],
        SAFE: [GOOD, INVALID],
    }[state]
    for events in script:
        machine.step(events)
    assert machine.state is state
    return machine


def _expected_flags(events: PeriodEvents) -> FaultFlag:
    flags = FaultFlag.NONE
    if not events.inputs_fresh:
        flags |= FaultFlag.SENSOR_TIMEOUT
    if not events.inputs_valid:
        flags |= FaultFlag.SENSOR_INVALID
    if not events.controller_output_finite:
        flags |= FaultFlag.NON_FINITE
    return flags


def test_the_table_has_every_row() -> None:
    assert len(TRANSITIONS) == 4 * 2 * 2 * 2


@pytest.mark.parametrize("auto_engage", [False, True])
@pytest.mark.parametrize("state", list(DaemonState))
def test_every_state_and_event_combination(state: DaemonState, auto_engage: bool) -> None:
    for events in _all_events():
        machine = _machine_in(state, auto_engage)
        inputs_good = events.inputs_valid and events.inputs_fresh
        wanted = not events.disable_requested and (events.enable_requested or auto_engage)
        expected_state, expected_reset = TRANSITIONS[
            (state, inputs_good, events.controller_output_finite, wanted)
        ]
        decision = machine.step(events)
        context = f"{state.name} auto_engage={auto_engage} {events}"
        assert decision.state is expected_state, context
        assert machine.state is expected_state, context
        assert decision.previous_state is state, context
        assert decision.engaged == (expected_state is ACTIVE), context
        assert decision.reset_controller == expected_reset, context
        assert decision.fault_flags == _expected_flags(events), context
        if expected_state is not SAFE:
            assert decision.safe_reason == FaultFlag.NONE, context


def test_safe_reason_names_the_fault_that_caused_safe_and_is_kept_while_safe() -> None:
    machine = _machine_in(ACTIVE, auto_engage=False)
    first = machine.step(dataclasses.replace(GOOD_ENABLED, controller_output_finite=False))
    assert first.state is SAFE and first.safe_reason == FaultFlag.NON_FINITE
    held = machine.step(STALE)
    assert held.safe_reason == FaultFlag.NON_FINITE
    assert held.fault_flags == FaultFlag.SENSOR_TIMEOUT
    left = machine.step(GOOD_ENABLED)
    assert left.state is STANDBY and left.safe_reason == FaultFlag.NONE


@pytest.mark.parametrize(
    ("events", "reason"),
    [
        (STALE, FaultFlag.SENSOR_TIMEOUT),
        (INVALID, FaultFlag.SENSOR_INVALID),
        (
            PeriodEvents(inputs_valid=False, inputs_fresh=False, controller_output_finite=False),
            FaultFlag.SENSOR_TIMEOUT | FaultFlag.SENSOR_INVALID | FaultFlag.NON_FINITE,
        ),
    ],
)
def test_safe_reason_from_active(events: PeriodEvents, reason: FaultFlag) -> None:
    decision = _machine_in(ACTIVE, auto_engage=False).step(events)
    assert decision.state is SAFE and not decision.engaged
    assert decision.safe_reason == reason


def test_safe_reason_from_standby_ignores_the_idle_controller() -> None:
    machine = _machine_in(STANDBY, auto_engage=False)
    decision = machine.step(dataclasses.replace(INVALID, controller_output_finite=False))
    assert decision.safe_reason == FaultFlag.SENSOR_INVALID


def test_recovery_needs_the_configured_consecutive_good_periods() -> None:
    machine = StateMachine(StateMachineSettings(valid_periods_to_recover=3))
    assert [machine.step(GOOD_ENABLED).state for _ in range(3)] == [INIT, INIT, STANDBY]
    engage = machine.step(GOOD_ENABLED)
    assert engage.state is ACTIVE and engage.reset_controller
    steady = [machine.step(GOOD_ENABLED) for _ in range(3)]
    assert all(d.state is ACTIVE and d.engaged and not d.reset_controller for d in steady)
    assert machine.step(STALE).state is SAFE
    # two good, one bad (the count restarts), then three good -> STANDBY, then ACTIVE
    sequence = [GOOD_ENABLED, GOOD_ENABLED, INVALID, GOOD_ENABLED, GOOD_ENABLED, GOOD_ENABLED]
    assert [machine.step(events).state for events in sequence] == [
        SAFE, SAFE, SAFE, SAFE, SAFE, STANDBY,
    ]
    again = machine.step(GOOD_ENABLED)
    assert again.state is ACTIVE and again.reset_controller
    assert machine.engagements == 2 and machine.safe_entries == 1


def test_sensor_frames_stop_safe_at_once_with_the_controller_disengaged() -> None:
    machine = _machine_in(ACTIVE, auto_engage=False)
    decision = machine.step(STALE)
    assert decision == Decision(
        state=SAFE,
        previous_state=ACTIVE,
        engaged=False,
        reset_controller=False,
        fault_flags=FaultFlag.SENSOR_TIMEOUT,
        safe_reason=FaultFlag.SENSOR_TIMEOUT,
    )


def test_disable_request_overrides_auto_engage_and_enable() -> None:
    machine = _machine_in(ACTIVE, auto_engage=True)
    disable = PeriodEvents(inputs_valid=True, enable_requested=True, disable_requested=True)
    assert machine.step(disable).state is STANDBY
    assert machine.step(disable).state is STANDBY
    assert machine.step(GOOD).state is ACTIVE  # auto_engage, no request needed


def test_without_auto_engage_the_enable_request_is_a_level() -> None:
    machine = _machine_in(STANDBY, auto_engage=False)
    assert machine.step(GOOD).state is STANDBY
    assert machine.step(GOOD_ENABLED).state is ACTIVE
    assert machine.step(GOOD_ENABLED).state is ACTIVE
    assert machine.step(GOOD).state is STANDBY


def test_reset_returns_to_init_and_clears_counts() -> None:
    machine = _machine_in(SAFE, auto_engage=False)
    machine.reset()
    assert machine.state is INIT
    assert machine.safe_entries == 0 and machine.engagements == 0


def test_wire_numbering_and_flag_bits() -> None:
    assert [int(state) for state in (INIT, STANDBY, ACTIVE, SAFE)] == [0, 1, 2, 3]
    assert FaultFlag.SENSOR_TIMEOUT == 1
    assert FaultFlag.SENSOR_INVALID == 2
    assert FaultFlag.NON_FINITE == 16


def test_events_and_decisions_are_frozen() -> None:
    decision = StateMachine().step(GOOD)
    with pytest.raises(dataclasses.FrozenInstanceError):
        decision.engaged = True  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        GOOD.inputs_valid = False  # type: ignore[misc]


@pytest.mark.parametrize("bad", [0, -1, True, 2.0, "3"])
def test_settings_reject_bad_recovery_counts(bad: object) -> None:
    with pytest.raises(ValueError, match="valid_periods_to_recover"):
        StateMachineSettings(valid_periods_to_recover=bad)  # type: ignore[arg-type]
