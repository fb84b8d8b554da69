"""Passive suspension: the valve stays closed (u = 0), the bellow keeps its air mass."""

from __future__ import annotations

from pneusus_hil.control.base import ControlOutput, Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import make_reference


class PassiveController:
    """u = 0 V at every step; the reference against which comfort gains are measured.

    It reports e1 = x1 - x_d(t) against the same reference the active controllers would track
    (``parameters.reference``), so the runs are judged alike. No funnel: no touches, no re-plans.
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

    def reset(self) -> None:
        """The reference restarts."""
        self.reference.reset()

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """Return 0 V; the tracking error e1 = x1 - x_d is reported for the figures."""
        reference = self.reference.step(
            t_s, measurement.wheel_height_m, measurement.wheel_velocity_m_s
        )
        return ControlOutput(
            0.0,
            {
                "tracking_error_m": measurement.body_height_m - reference.height_m,
                "reference_height_m": reference.height_m,
            },
        )
