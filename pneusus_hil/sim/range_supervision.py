"""The daemon's reaction to a saturated height reading, for the offline sensor path.

A height at the limit of its DBC range is not a measurement: the daemon makes that period's
inputs invalid, goes SAFE (0 V) and, once the heights have been back in range for
``valid_periods_to_recover`` periods, passes STANDBY and re-engages the next period, bumpless,
with the estimator restarted (:mod:`pneusus_hil.daemon.core`). :class:`RangeSupervision` wraps
the controller of :func:`pneusus_hil.sim.hil_reference.run_hil_reference` so that the offline
sensor path does the same, with the daemon's own :class:`~pneusus_hil.daemon.state_machine.
StateMachine` told only whether a height saturated (the daemon's other reasons for SAFE are
not reproduced offline).
Until a height saturates it passes every call through unchanged, so a run that never reaches
the range is the run without it, float for float. Out of ACTIVE the output is 0 V with the
last engaged step's signals held (its reference, funnel and counts: the KPIs judge the whole
run against them; a run that saturates in its first period has none, and its KPIs end there).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pneusus_hil.can.frames import DaemonState
from pneusus_hil.control.base import (
    DEFAULT_COMMAND_RATE_LIMIT_V_S,
    Controller,
    ControlOutput,
    Measurement,
)
from pneusus_hil.daemon.state_machine import PeriodEvents, StateMachine, StateMachineSettings

_GOOD = PeriodEvents(inputs_valid=True)
_SATURATED = PeriodEvents(inputs_valid=False)


class RangeSupervision:
    """A controller whose output is 0 V from a period with a saturated height until the
    daemon's recovery would re-engage it.

    Args:
        controller: the controller to supervise (any :class:`~pneusus_hil.control.base.
            Controller`).
        restart_measurement: called at a re-engagement; restarts the path's estimator and
            returns the measurement the daemon starts the controller from.
        last_voltage_v: the voltage the safety gate applied last (V), for the bumpless start.
        recover_periods: good periods in SAFE before STANDBY (the daemon's
            ``valid_periods_to_recover``).
        command_rate_limit_v_s: the safety gate's rate limit (V/s).
        limits_m: the height signals' DBC range (m); a reading on or beyond it is saturated.

    Call :meth:`saw_height` with every height reading the path delivers; :attr:`engaged` says
    whether the safety gate is to be engaged this period.
    """

    def __init__(
        self,
        controller: Controller,
        restart_measurement: Callable[[], Measurement],
        last_voltage_v: Callable[[], float],
        recover_periods: int = StateMachineSettings().valid_periods_to_recover,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
        limits_m: tuple[float, float] = (-math.inf, math.inf),
    ) -> None:
        self.controller = controller
        self.name = controller.name
        self.period_s = controller.period_s
        self.signal_names = controller.signal_names
        self._restart_measurement = restart_measurement
        self._last_voltage_v = last_voltage_v
        self.state_machine = StateMachine(
            StateMachineSettings(auto_engage=True, valid_periods_to_recover=recover_periods))
        self.command_rate_limit_v_s = command_rate_limit_v_s
        self.low_m, self.high_m = limits_m
        self.reset()

    @property
    def funnel_touches(self) -> int:
        """The supervised controller's (the Controller protocol)."""
        return self.controller.funnel_touches

    @property
    def funnel_replans(self) -> int:
        """The supervised controller's (the Controller protocol)."""
        return self.controller.funnel_replans

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """Reset the controller (same arguments) and the supervision: the state machine walked
        to ACTIVE, as the daemon's is before a run."""
        self.controller.reset(initial_measurement, initial_command_v, command_rate_limit_v_s)
        self.state_machine.reset()
        while self.state_machine.state is not DaemonState.ACTIVE:
            self.state_machine.step(_GOOD)
        self._saturated = False
        self.engaged = True
        self._restarted = False
        self._steps = 0
        self._safe_output = ControlOutput(0.0)
        self.safe_periods = 0
        self.safe_episodes = 0

    def saw_height(self, reading_m: float) -> float:
        """Note a height reading (m) of this period; returns it unchanged."""
        if reading_m <= self.low_m or reading_m >= self.high_m:
            self._saturated = True
        return reading_m

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """The controller's output, or 0 V while the daemon would not be ACTIVE."""
        saturated, self._saturated = self._saturated, False
        decision = self.state_machine.step(_SATURATED if saturated else _GOOD)
        self.engaged = decision.engaged
        if decision.state is DaemonState.SAFE and decision.previous_state is not DaemonState.SAFE:
            self.safe_episodes += 1
        if not decision.engaged:
            self.safe_periods += 1
            return self._safe_output
        if decision.reset_controller:
            self._restarted = True
            self._steps = 0
            measurement = self._restart_measurement()
            self.controller.reset(measurement, self._last_voltage_v(), self.command_rate_limit_v_s)
        if self._restarted:  # the daemon's time since engagement
            t_s = self._steps * self.period_s
            self._steps += 1
        output = self.controller.step(t_s, measurement)
        self._safe_output = ControlOutput(0.0, output.signals)  # what SAFE holds (0 V)
        return output
