"""Road profiles z_r(t) seen by the tire.

Each profile has ``height_m(t_s)`` and ``velocity_m_s(t_s)`` (the time derivative, needed by the
tire damping term c_t (z_u' - z_r')).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class RoadProfile(Protocol):
    """Road height under the tire as a function of time."""

    def height_m(self, t_s: float) -> float:
        """Road height z_r in m at time ``t_s``."""
        ...

    def velocity_m_s(self, t_s: float) -> float:
        """Time derivative of the road height in m/s at time ``t_s``."""
        ...


@dataclass(frozen=True)
class SineRoad:
    """z_r = amplitude_m sin(2 pi frequency_hz t); the paper uses 0.02 m at 1 Hz."""

    amplitude_m: float = 0.02
    frequency_hz: float = 1.0

    def height_m(self, t_s: float) -> float:
        return self.amplitude_m * math.sin(2.0 * math.pi * self.frequency_hz * t_s)

    def velocity_m_s(self, t_s: float) -> float:
        omega = 2.0 * math.pi * self.frequency_hz
        return self.amplitude_m * omega * math.cos(omega * t_s)


@dataclass(frozen=True)
class FlatRoad:
    """z_r = 0."""

    def height_m(self, t_s: float) -> float:
        return 0.0

    def velocity_m_s(self, t_s: float) -> float:
        return 0.0
