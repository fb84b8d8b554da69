"""Passive suspension: the valve stays closed (u = 0), the bellow keeps its air mass."""

from __future__ import annotations

from pneusus_hil.control.base import ControlOutput, Measurement
from pneusus_hil.control.parameters import ControllerParameters


class PassiveController:
    """u = 0 V at every step; the reference against which comfort gains are measured."""

    name = "passive"

    def __init__(self, parameters: ControllerParameters, period_s: float) -> None:
        self.parameters = parameters
        self.period_s = period_s

    def reset(self) -> None:
        """Nothing to reset."""

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """Return 0 V; the tracking error e1 = x1 - x_d is reported for the figures."""
        error_m = measurement.body_height_m - self.parameters.desired_height_m
        return ControlOutput(0.0, {"tracking_error_m": error_m})
