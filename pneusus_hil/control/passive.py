"""Passive suspension: the valve stays closed (u = 0), the bellow keeps its air mass."""

from __future__ import annotations

from pneusus_hil.control.base import (
    DEFAULT_COMMAND_RATE_LIMIT_V_S,
    CommandTransfer,
    ControlOutput,
    Measurement,
    control_output,
    restart_reference_and_command,
)
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import make_reference


class PassiveController:
    """u = 0 V at every step; the reference against which comfort gains are measured.

    It reports e1 = x1 - x_d(t) against the same reference the active controllers would track
    (``parameters.reference``), so the runs are judged alike. No funnel: no touches, no re-plans.
    After a bumpless start (a switch to passive at run time) the command goes from the voltage
    last applied to 0 V at the rate limit (:class:`~pneusus_hil.control.base.CommandTransfer`;
    one period at 500 Hz from anywhere within +-10 V).
    """

    name = "passive"
    signal_names: tuple[str, ...] = ("tracking_error_m", "reference_height_m")
    funnel_touches = 0
    funnel_replans = 0

    def __init__(self, parameters: ControllerParameters, period_s: float) -> None:
        self.parameters = parameters
        self.period_s = period_s
        self.reference = make_reference(
            parameters.reference, parameters.desired_height_m, period_s
        )
        self.transfer = CommandTransfer()

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """The reference restarts; with a measurement it keeps its demand estimate and the
        command goes from ``initial_command_v`` to 0 V at the rate limit."""
        restart_reference_and_command(self.reference, self.transfer, initial_measurement,
                                      initial_command_v, command_rate_limit_v_s, self.period_s)

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """Return 0 V; the tracking error e1 = x1 - x_d is reported for the figures."""
        reference = self.reference.step(
            t_s, measurement.wheel_height_m, measurement.wheel_velocity_m_s,
            measurement.body_height_m, measurement.body_velocity_m_s,
        )
        return control_output(
            self.transfer.apply(0.0),
            {
                "tracking_error_m": measurement.body_height_m - reference.height_m,
                "reference_height_m": reference.height_m,
            },
        )
