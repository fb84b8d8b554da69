"""The references that never move: the paper's constant x_d and a sine of time (a test
signal)."""

from __future__ import annotations

import math

from pneusus_hil.control.reference.base import ReferenceSample, reference_sample


class ConstantReference:
    """x_d = height_m for ever (the paper's x_d = 0 by default)."""

    def __init__(self, height_m: float = 0.0) -> None:
        self.sample = ReferenceSample(height_m)

    def reset(self) -> None:
        """Stateless."""

    def warm_reset(self) -> None:
        """Stateless."""

    def step(
        self, t_s: float, wheel_height_m: float, wheel_velocity_m_s: float,
        body_height_m: float = math.nan, body_velocity_m_s: float = 0.0,
    ) -> ReferenceSample:
        """The constant sample."""
        return self.sample

    def observe_command(self, saturated: bool) -> None:
        """Not used."""

    def keep_error_within(
        self, body_height_m: float, sample: ReferenceSample, lower_m: float, upper_m: float
    ) -> ReferenceSample:
        """A constant x_d is the objective itself: never moved."""
        return sample


class SineReference:
    """x_d = offset_m + amplitude_m sin(2 pi frequency_hz t), exact derivatives (a test signal)."""

    def __init__(self, offset_m: float, amplitude_m: float, frequency_hz: float) -> None:
        self.offset_m = offset_m
        self.amplitude_m = amplitude_m
        self.angular_frequency_rad_s = 2.0 * math.pi * frequency_hz

    def reset(self) -> None:
        """Stateless."""

    def warm_reset(self) -> None:
        """Stateless (the time since engagement restarts, so does the sine)."""

    def step(
        self, t_s: float, wheel_height_m: float, wheel_velocity_m_s: float,
        body_height_m: float = math.nan, body_velocity_m_s: float = 0.0,
    ) -> ReferenceSample:
        """The sine and its exact derivatives at ``t_s``."""
        w = self.angular_frequency_rad_s
        a = self.amplitude_m
        sine, cosine = math.sin(w * t_s), math.cos(w * t_s)
        return reference_sample(
            self.offset_m + a * sine, a * w * cosine, -a * w * w * sine, -a * w * w * w * cosine
        )

    def observe_command(self, saturated: bool) -> None:
        """Not used."""

    def keep_error_within(
        self, body_height_m: float, sample: ReferenceSample, lower_m: float, upper_m: float
    ) -> ReferenceSample:
        """A test signal of time alone: never moved."""
        return sample
