"""Engage/disengage state machine of the daemon: a small pure class stepped once per period.

States (numbered as ``CommandDaemonState`` / ``StatusDaemonState`` on the bus)::

    INIT    0  after start: valve 0 V, waiting for valid inputs
    STANDBY 1  inputs valid, valve 0 V, controller not running
    ACTIVE  2  controller engaged; its time starts at engagement
    SAFE    3  a fault: valve 0 V (holds the bellow pressure) until inputs recover

Per period the daemon passes the :class:`PeriodEvents` and applies the :class:`Decision`. The
inputs are *good* when they are fresh and valid. One
transition per period, decided in this order of priority:

=========  ======================================================  ==========================
state      condition                                               next state
=========  ======================================================  ==========================
INIT       inputs good for ``valid_periods_to_recover`` periods     STANDBY
INIT       otherwise                                               INIT
STANDBY    inputs not good                                         SAFE
STANDBY    inputs good and engagement wanted                       ACTIVE (reset controller)
STANDBY    otherwise                                               STANDBY
ACTIVE     inputs not good, or the controller output not finite    SAFE
ACTIVE     engagement no longer wanted                             STANDBY
ACTIVE     otherwise                                               ACTIVE
SAFE       inputs good for ``valid_periods_to_recover`` periods     STANDBY
SAFE       otherwise                                               SAFE
=========  ======================================================  ==========================

*Engagement wanted* = not ``disable_requested`` and (``enable_requested`` or the setting
``auto_engage``). The consecutive-good count restarts at every period that is not good and at
every entry into INIT or SAFE; the period that completes the count is the one that moves to
STANDBY, so SAFE -> STANDBY -> ACTIVE takes at least ``valid_periods_to_recover + 1`` periods.
``controller_output_finite`` is about the controller output of the *previous* period (the
daemon learns it only after stepping the controller; the safety gate already sent 0 V for that
output) and counts only in ACTIVE. A disable request never overrides a fault: a fault wins.

Fault flags: the :class:`~pneusus_hil.can.frames.FaultFlag` bits of the ``ControllerStatus``
frame that the state machine decides: ``SENSOR_TIMEOUT`` (a control-relevant frame timed out),
``SENSOR_INVALID`` (a control-relevant frame failed its checks, or the estimate built from it is
unusable) and ``NON_FINITE`` (the controller produced a non-finite or invalid output). The daemon
core adds the other bits of the frame.

``safe_reason`` holds the flags that caused the last entry into SAFE, kept while in SAFE and
cleared when SAFE is left.
"""

from __future__ import annotations

from dataclasses import dataclass

from pneusus_hil.can.frames import DaemonState, FaultFlag

__all__ = [
    "DaemonState",
    "Decision",
    "PeriodEvents",
    "StateMachine",
    "StateMachineSettings",
]


@dataclass(frozen=True)
class StateMachineSettings:
    """Behaviour of the state machine.

    Attributes:
        auto_engage: engage without a supervisor enable request (a disable request still wins).
        valid_periods_to_recover: consecutive periods with good inputs needed to leave INIT or
            SAFE for STANDBY (>= 1).
    """

    auto_engage: bool = False
    valid_periods_to_recover: int = 10

    def __post_init__(self) -> None:
        if isinstance(self.valid_periods_to_recover, bool) or not isinstance(
            self.valid_periods_to_recover, int
        ):
            raise ValueError("valid_periods_to_recover must be an integer")
        if self.valid_periods_to_recover < 1:
            raise ValueError("valid_periods_to_recover must be at least 1")


@dataclass(frozen=True, slots=True)
class PeriodEvents:
    """What the daemon observed in one period.

    Attributes:
        inputs_valid: every control-relevant frame passed its checks (E2E, counter, range) and
            the estimate built from them is usable (for example settled).
        enable_requested: the supervisor currently requests active control (level, not edge).
        inputs_fresh: no control-relevant frame has timed out.
        disable_requested: an explicit request to stand by; overrides ``auto_engage``.
        controller_output_finite: the previous period's controller output was finite and valid
            (pass True when the controller did not run).
    """

    inputs_valid: bool
    enable_requested: bool = False
    inputs_fresh: bool = True
    disable_requested: bool = False
    controller_output_finite: bool = True


@dataclass(frozen=True, slots=True)
class Decision:
    """What the daemon must do this period.

    Attributes:
        state: the state after this period's transition.
        previous_state: the state before it.
        engaged: run the controller and pass its output to the safety gate (state is ACTIVE);
            otherwise command 0 V.
        reset_controller: this period engages: reset the controller and start its time at 0 s
            before stepping it.
        fault_flags: this period's :class:`FaultFlag` bits.
        safe_reason: the flags that caused the current SAFE state (0 outside SAFE).
    """

    state: DaemonState
    previous_state: DaemonState
    engaged: bool
    reset_controller: bool
    fault_flags: FaultFlag
    safe_reason: FaultFlag


_INIT, _STANDBY, _ACTIVE, _SAFE = (
    DaemonState.INIT, DaemonState.STANDBY, DaemonState.ACTIVE, DaemonState.SAFE)
_NO_FAULT = FaultFlag.NONE


class StateMachine:
    """INIT -> STANDBY -> ACTIVE, SAFE on faults (see the module docstring for the table)."""

    def __init__(self, settings: StateMachineSettings | None = None) -> None:
        self.settings = settings if settings is not None else StateMachineSettings()
        self.reset()

    def reset(self) -> None:
        """Back to INIT with every count cleared."""
        self._state = DaemonState.INIT
        self._good_periods = 0
        self._safe_reason = FaultFlag.NONE
        self.safe_entries = 0
        self.engagements = 0

    @property
    def state(self) -> DaemonState:
        """The current state."""
        return self._state

    def step(self, events: PeriodEvents) -> Decision:
        """Advance one period with ``events``."""
        previous = self._state
        fresh, valid = events.inputs_fresh, events.inputs_valid
        good = fresh and valid
        input_faults = _NO_FAULT
        if not good:  # (an enum member's look-up and its | cost about 0.1 and 1 us each)
            if not fresh:
                input_faults |= FaultFlag.SENSOR_TIMEOUT
            if not valid:
                input_faults |= FaultFlag.SENSOR_INVALID
        flags = input_faults
        if not events.controller_output_finite:
            flags |= FaultFlag.NON_FINITE
        wanted = not events.disable_requested and (
            events.enable_requested or self.settings.auto_engage
        )
        reset_controller = False
        if previous is _INIT or previous is _SAFE:
            self._good_periods = self._good_periods + 1 if good else 0
            if self._good_periods >= self.settings.valid_periods_to_recover:
                self._state = _STANDBY
        elif previous is _STANDBY:
            if not good:
                self._enter_safe(input_faults)
            elif wanted:
                self._state = _ACTIVE
                reset_controller = True
                self.engagements += 1
        else:  # ACTIVE
            if not good or not events.controller_output_finite:
                self._enter_safe(flags)
            elif not wanted:
                self._state = _STANDBY
        state = self._state
        if state is not _SAFE:
            self._safe_reason = _NO_FAULT
        # state, previous_state, engaged, reset_controller, fault_flags, safe_reason
        return Decision(state, previous, state is _ACTIVE, reset_controller, flags,
                        self._safe_reason)

    def force_safe(self, reason: FaultFlag) -> None:
        """Go to SAFE now for ``reason``, whatever the state (the process is stopping or a
        failure outside the control period was caught); recovery then follows the table."""
        self._enter_safe(reason)

    def _enter_safe(self, reason: FaultFlag) -> None:
        self._state = DaemonState.SAFE
        self._safe_reason = reason
        self._good_periods = 0
        self.safe_entries += 1
