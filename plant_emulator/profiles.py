"""Sprung-mass profiles m_s(t): the paper's 550 + 100 sin(pi t), a constant and a step.

Each profile is a small frozen object with ``mass_kg(t_s)``; time is seconds since the start of
the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from pneusus_hil.data_classes import PickledByFields


class MassProfile(Protocol):
    """Sprung mass as a function of time."""

    def mass_kg(self, t_s: float) -> float:
        """Sprung mass in kg at time ``t_s``."""
        ...


@dataclass(frozen=True)
class ConstantMass(PickledByFields):
    """m_s(t) = mass_kg."""

    value_kg: float = 550.0

    def mass_kg(self, t_s: float) -> float:
        return self.value_kg


@dataclass(frozen=True)
class SineMass(PickledByFields):
    """m_s(t) = mean_kg + amplitude_kg sin(angular_frequency_rad_s t); the paper's load profile."""

    mean_kg: float = 550.0
    amplitude_kg: float = 100.0
    angular_frequency_rad_s: float = math.pi

    def mass_kg(self, t_s: float) -> float:
        return self.mean_kg + self.amplitude_kg * math.sin(self.angular_frequency_rad_s * t_s)


@dataclass(frozen=True)
class StepMass(PickledByFields):
    """m_s(t) = initial_kg before step_time_s and final_kg from then on (passengers boarding)."""

    initial_kg: float = 550.0
    final_kg: float = 650.0
    step_time_s: float = 1.0

    def mass_kg(self, t_s: float) -> float:
        return self.initial_kg if t_s < self.step_time_s else self.final_kg
