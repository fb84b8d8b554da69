"""Road profiles z_r(t) seen by the tire.

Each profile has ``height_m(t_s)`` and ``velocity_m_s(t_s)`` (the time derivative, needed by the
tire damping term c_t (z_u' - z_r')). Both are called eight times per RK4 substep from pure
Python, so every profile evaluates in plain float arithmetic: the random ISO 8608 road is
precomputed with numpy once and then read from Python lists (see :class:`Iso8608Road`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from mypy_extensions import mypyc_attr

from pneusus_hil.data_classes import PickledByFields, reduce_by_fields


class RoadProfile(Protocol):
    """Road height under the tire as a function of time."""

    def height_m(self, t_s: float) -> float:
        """Road height z_r in m at time ``t_s``."""
        ...

    def velocity_m_s(self, t_s: float) -> float:
        """Time derivative of the road height in m/s at time ``t_s``."""
        ...


@dataclass(frozen=True)
class SineRoad(PickledByFields):
    """z_r = amplitude_m sin(2 pi frequency_hz t); the paper uses 0.02 m at 1 Hz."""

    amplitude_m: float = 0.02
    frequency_hz: float = 1.0

    def height_m(self, t_s: float) -> float:
        return self.amplitude_m * math.sin(2.0 * math.pi * self.frequency_hz * t_s)

    def velocity_m_s(self, t_s: float) -> float:
        omega = 2.0 * math.pi * self.frequency_hz
        return self.amplitude_m * omega * math.cos(omega * t_s)


@dataclass(frozen=True)
class FlatRoad(PickledByFields):
    """z_r = 0."""

    def height_m(self, t_s: float) -> float:
        return 0.0

    def velocity_m_s(self, t_s: float) -> float:
        return 0.0


def _check_crossing(speed_m_s: float, start_time_s: float, feature: str) -> None:
    """A road feature crossed at ``speed_m_s`` (m/s, positive) from ``start_time_s`` (s, not
    negative); ValueError naming the ``feature`` otherwise."""
    if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
        raise ValueError(f"the vehicle speed must be positive, not {speed_m_s!r} m/s")
    if not (math.isfinite(start_time_s) and start_time_s >= 0.0):
        raise ValueError(f"the {feature} start time may not be negative, not {start_time_s!r} s")


@dataclass(frozen=True)
class BumpRoad(PickledByFields):
    """A single (1 - cos) bump crossed at constant speed.

    z_r = amplitude_m / 2 (1 - cos(2 pi speed_m_s (t - start_time_s) / length_m)) while the tire is
    on the bump, start_time_s <= t <= start_time_s + length_m / speed_m_s, and 0 otherwise. The
    velocity is the exact time derivative; height and velocity are continuous.

    Attributes:
        amplitude_m: bump height a in m (negative for a pothole).
        length_m: bump length L along the road in m.
        speed_m_s: vehicle speed V in m/s.
        start_time_s: time t0 in s at which the tire reaches the bump.
    """

    amplitude_m: float = 0.05
    length_m: float = 5.0
    speed_m_s: float = 10.0
    start_time_s: float = 1.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.amplitude_m):
            raise ValueError(f"the bump amplitude must be finite, not {self.amplitude_m!r} m")
        if not (math.isfinite(self.length_m) and self.length_m > 0.0):
            raise ValueError(f"the bump length must be positive, not {self.length_m!r} m")
        _check_crossing(self.speed_m_s, self.start_time_s, "bump")

    @property
    def duration_s(self) -> float:
        """Time in s the tire spends on the bump, L / V."""
        return self.length_m / self.speed_m_s

    def height_m(self, t_s: float) -> float:
        tau = t_s - self.start_time_s
        if tau < 0.0 or tau > self.length_m / self.speed_m_s:
            return 0.0
        return 0.5 * self.amplitude_m * (
            1.0 - math.cos(2.0 * math.pi * self.speed_m_s * tau / self.length_m)
        )

    def velocity_m_s(self, t_s: float) -> float:
        tau = t_s - self.start_time_s
        if tau < 0.0 or tau > self.length_m / self.speed_m_s:
            return 0.0
        omega = 2.0 * math.pi * self.speed_m_s / self.length_m
        return 0.5 * self.amplitude_m * omega * math.sin(omega * tau)


@dataclass(frozen=True)
class StepRoad(PickledByFields):
    """A change of road level crossed at constant speed: a kerb, a ramp or a table-top hump.

    From ``start_time_s`` the road rises by ``amplitude_m`` (falls, if negative) along a
    half-cosine ramp of ``ramp_length_m``: z_r = a/2 (1 - cos(pi tau / T)), T = ramp_length_m /
    speed_m_s, tau = t - start_time_s. Without a plateau length the new level stays (a kerb or a
    step onto a higher carriageway); with one the road returns to 0 along the same ramp after
    ``plateau_length_m`` (a table-top speed hump, or a trench if negative). Height and velocity
    are continuous and the velocity is the exact time derivative.

    Attributes:
        amplitude_m: level change a in m (negative: down).
        ramp_length_m: length of each ramp along the road in m.
        speed_m_s: vehicle speed V in m/s.
        start_time_s: time t0 in s at which the tire reaches the ramp.
        plateau_length_m: length of the raised (lowered) level in m; None: it stays.
    """

    amplitude_m: float = 0.05
    ramp_length_m: float = 0.5
    speed_m_s: float = 10.0
    start_time_s: float = 1.0
    plateau_length_m: float | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.amplitude_m):
            raise ValueError(f"the step height must be finite, not {self.amplitude_m!r} m")
        if not (math.isfinite(self.ramp_length_m) and self.ramp_length_m > 0.0):
            raise ValueError(f"the ramp length must be positive, not {self.ramp_length_m!r} m")
        _check_crossing(self.speed_m_s, self.start_time_s, "step")
        plateau = self.plateau_length_m
        if plateau is not None and not (math.isfinite(plateau) and plateau > 0.0):
            raise ValueError(f"the plateau length must be positive, not {plateau!r} m")

    @property
    def ramp_duration_s(self) -> float:
        """Time in s the tire spends on one ramp, T = ramp_length_m / speed_m_s."""
        return self.ramp_length_m / self.speed_m_s

    def _phase(self, t_s: float) -> tuple[int, float]:
        """(segment, time into it in s): 0 before, 1 rising, 2 level, 3 returning, 4 after."""
        tau = t_s - self.start_time_s
        ramp_s = self.ramp_duration_s
        if tau < 0.0:
            return 0, tau
        if tau < ramp_s:
            return 1, tau
        if self.plateau_length_m is None:
            return 2, tau - ramp_s
        level_end_s = ramp_s + self.plateau_length_m / self.speed_m_s
        if tau < level_end_s:
            return 2, tau - ramp_s
        if tau < level_end_s + ramp_s:
            return 3, tau - level_end_s
        return 4, tau - level_end_s - ramp_s

    def height_m(self, t_s: float) -> float:
        segment, tau = self._phase(t_s)
        if segment == 1:
            return 0.5 * self.amplitude_m * (1.0 - math.cos(math.pi * tau / self.ramp_duration_s))
        if segment == 2:
            return self.amplitude_m
        if segment == 3:
            return 0.5 * self.amplitude_m * (1.0 + math.cos(math.pi * tau / self.ramp_duration_s))
        return 0.0

    def velocity_m_s(self, t_s: float) -> float:
        segment, tau = self._phase(t_s)
        if segment not in (1, 3):
            return 0.0
        omega = math.pi / self.ramp_duration_s
        rate = 0.5 * self.amplitude_m * omega * math.sin(omega * tau)
        return rate if segment == 1 else -rate


REFERENCE_SPATIAL_FREQUENCY_CYCLES_M = 0.1
"""n0 of ISO 8608, in cycles/m."""

ISO_8608_CLASS_PSD_M3: dict[str, float] = {
    "A": 16e-6,
    "B": 64e-6,
    "C": 256e-6,
    "D": 1024e-6,
    "E": 4096e-6,
}
"""Geometric-mean displacement PSD G_d(n0) of each ISO 8608 road class, in m^3 (m^2 per cycle/m)."""


def iso8608_displacement_psd_m3(road_class: str, spatial_frequency_cycles_m: float) -> float:
    """One-sided displacement PSD G_d(n) = G_d(n0) (n / n0)^-2 of ``road_class``, in m^3."""
    if road_class not in ISO_8608_CLASS_PSD_M3:
        raise ValueError(
            f"the ISO 8608 road class must be one of {', '.join(ISO_8608_CLASS_PSD_M3)}, "
            f"not {road_class!r}"
        )
    ratio = spatial_frequency_cycles_m / REFERENCE_SPATIAL_FREQUENCY_CYCLES_M
    return ISO_8608_CLASS_PSD_M3[road_class] / (ratio * ratio)


_MAXIMUM_GRID_POINTS = 20_000_000
_GRID_POINTS_PER_SHORTEST_WAVE = 20


class HermiteTable:
    """A periodic signal and its slope on a uniform grid (node ``count`` repeats node 0),
    interpolated by cubic Hermite polynomials: the ISO 8608 road's height (m) and velocity
    (m/s) at any time (s). ``slopes`` are the derivatives times the grid step (m).

    A native class when compiled (the road's hot path); its road pickles without it
    (:meth:`Iso8608Road.__reduce__` rebuilds it from the road's fields)."""

    def __init__(self, heights: list[float], slopes: list[float], count: int,
                 inverse_step_1_s: float) -> None:
        self._heights = heights
        self._slopes = slopes
        self._count = count
        self._inverse_step_1_s = inverse_step_1_s

    def height_m(self, t_s: float) -> float:
        position = t_s * self._inverse_step_1_s
        index = math.floor(position)
        s = position - index
        index %= self._count
        heights = self._heights
        slopes = self._slopes
        z0 = heights[index]
        d0 = slopes[index]
        d1 = slopes[index + 1]
        change = heights[index + 1] - z0
        c2 = 3.0 * change - 2.0 * d0 - d1
        c3 = d0 + d1 - 2.0 * change
        return z0 + s * (d0 + s * (c2 + s * c3))

    def velocity_m_s(self, t_s: float) -> float:
        position = t_s * self._inverse_step_1_s
        index = math.floor(position)
        s = position - index
        index %= self._count
        heights = self._heights
        slopes = self._slopes
        d0 = slopes[index]
        d1 = slopes[index + 1]
        change = heights[index + 1] - heights[index]
        c2 = 3.0 * change - 2.0 * d0 - d1
        c3 = d0 + d1 - 2.0 * change
        return (d0 + s * (2.0 * c2 + 3.0 * s * c3)) * self._inverse_step_1_s


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class Iso8608Road:
    """Seeded random road of an ISO 8608 class, driven at constant speed.

    The profile is the sum of cosines z(x) = sum_k A_k cos(2 pi n_k x + phi_k) with n_k = k / L
    on the spatial band [lowest, highest] cycles/m, deterministic amplitudes
    A_k = sqrt(2 G_d(n_k) / L) (so its one-sided PSD is G_d(n) = G_d(n0) (n / n0)^-2 with the
    class's geometric-mean G_d(n0)) and phases phi_k uniform in [0, 2 pi) drawn from
    ``numpy.random.default_rng(seed)``. It is shifted so that z_r(0) = 0 (a constant offset does
    not change the PSD for n > 0); z_r'(0) is generally not zero.

    L = V * period_s with period_s = max(duration_s, 1 / (V * lowest)), so the whole band is
    represented even on a short run; the profile repeats with that period in time (also before
    t = 0).

    Evaluation: height and velocity are computed exactly (one inverse real FFT each) on a uniform
    time grid of step h = 1 / (20 V * highest), 20 points per shortest wave (0.88 ms at 20 m/s),
    and kept in two ``array("d")`` (16 bytes per point: 1.3 MB for 10 s at 20 m/s). Between grid
    points the height is the cubic Hermite interpolant of those exact values and slopes, and
    ``velocity_m_s`` is the exact time derivative of that interpolant, so the two are consistent
    and continuous. Per call this is one floor, four array reads and a Horner step in plain Python
    (about 0.5 us), with no numpy call. Give the run's duration: memory and set-up time grow
    with it (at most 2e7 grid points). The interpolation error of a wave of amplitude A and
    angular frequency omega is at most A (omega h)^4 / 384 in height and
    A omega (omega h)^3 / (72 sqrt 3) in velocity: 2.5e-5 and 2.5e-4 of the shortest wave's
    amplitudes; the longer waves, which carry almost all of the roughness, are far more accurate.

    Attributes:
        road_class: ISO 8608 class, "A" (very good) to "E" (very poor).
        speed_m_s: vehicle speed V in m/s.
        duration_s: minimum length of the generated profile in s of driving.
        seed: seed of the phase generator; equal seeds give equal roads.
        lowest_spatial_frequency_cycles_m: lower band edge in cycles/m (ISO 8608: 0.011).
        highest_spatial_frequency_cycles_m: upper band edge in cycles/m (ISO 8608: 2.83).
    """

    road_class: str = "C"
    speed_m_s: float = 20.0
    duration_s: float = 10.0
    seed: int = 0
    lowest_spatial_frequency_cycles_m: float = 0.011
    highest_spatial_frequency_cycles_m: float = 2.83
    _table: HermiteTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.road_class not in ISO_8608_CLASS_PSD_M3:
            raise ValueError(
                f"the ISO 8608 road class must be one of {', '.join(ISO_8608_CLASS_PSD_M3)}, "
                f"not {self.road_class!r}"
            )
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s > 0.0):
            raise ValueError(f"the vehicle speed must be positive, not {self.speed_m_s!r} m/s")
        if not (math.isfinite(self.duration_s) and 0.0 < self.duration_s <= 1e5):
            raise ValueError(
                f"the road duration must be positive and at most 1e5 s, not {self.duration_s!r} s"
            )
        seed: object = vars(self)["seed"]  # as given: compiled, self.seed would insist on int
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"the road seed must be a non-negative integer, not {seed!r}")
        low = self.lowest_spatial_frequency_cycles_m
        high = self.highest_spatial_frequency_cycles_m
        if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low < high <= 100.0):
            raise ValueError(
                "the spatial band needs 0 < lowest < highest <= 100 cycles/m, "
                f"not [{low!r}, {high!r}]"
            )
        if self.period_s / self.grid_step_s > _MAXIMUM_GRID_POINTS:
            raise ValueError(
                f"the road at {self.speed_m_s!r} m/s over {self.period_s:.6g} s needs more than "
                f"{_MAXIMUM_GRID_POINTS:.0e} grid points; give the run's duration, not more"
            )
        self._precompute()

    @property
    def period_s(self) -> float:
        """Length in s of the generated profile, after which it repeats."""
        return max(self.duration_s, 1.0 / (self.speed_m_s * self.lowest_spatial_frequency_cycles_m))

    @property
    def grid_step_s(self) -> float:
        """Step in s of the precomputed time grid (the period is an integer number of steps)."""
        shortest_wave_s = 1.0 / (self.speed_m_s * self.highest_spatial_frequency_cycles_m)
        target = shortest_wave_s / _GRID_POINTS_PER_SHORTEST_WAVE
        return self.period_s / _grid_count(self.period_s, target)

    def components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Spatial frequencies n_k in cycles/m, amplitudes A_k in m and phases phi_k in rad."""
        length_m = self.speed_m_s * self.period_s
        first = math.ceil(self.lowest_spatial_frequency_cycles_m * length_m - 1e-9)
        last = math.floor(self.highest_spatial_frequency_cycles_m * length_m + 1e-9)
        indices = np.arange(max(first, 1), last + 1)
        if indices.size == 0:
            raise ValueError(
                f"a road of {length_m:.6g} m has no wave inside the spatial band; make it longer"
            )
        frequencies = indices / length_m
        psd = ISO_8608_CLASS_PSD_M3[self.road_class] * (
            REFERENCE_SPATIAL_FREQUENCY_CYCLES_M / frequencies
        ) ** 2
        amplitudes = np.sqrt(2.0 * psd / length_m)
        phases = np.random.default_rng(self.seed).uniform(0.0, 2.0 * math.pi, indices.size)
        return frequencies, amplitudes, phases

    def _precompute(self) -> None:
        step_s = self.grid_step_s
        count = round(self.period_s / step_s)
        length_m = self.speed_m_s * self.period_s
        frequencies, amplitudes, phases = self.components()
        indices = np.rint(frequencies * length_m).astype(int)
        spectrum = np.zeros(count // 2 + 1, dtype=complex)
        spectrum[indices] = 0.5 * count * amplitudes * np.exp(1j * phases)
        height = np.fft.irfft(spectrum, n=count)
        angular = 2.0 * math.pi * self.speed_m_s * np.arange(spectrum.size) / length_m
        velocity = np.fft.irfft(1j * angular * spectrum, n=count)
        height -= height[0]
        # One extra node closes the period so that node i + 1 always exists.
        heights = np.append(height, height[0])
        slopes = step_s * np.append(velocity, velocity[0])
        object.__setattr__(self, "_table", HermiteTable(heights.tolist(), slopes.tolist(),
                                                        count, 1.0 / step_s))

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled as its fields; the table is rebuilt from them (the same floats). A plain
        class when compiled (its seed check needs the value as given), so not a
        :class:`PickledByFields`."""
        return reduce_by_fields(self)

    def height_m(self, t_s: float) -> float:
        return self._table.height_m(t_s)

    def velocity_m_s(self, t_s: float) -> float:
        return self._table.velocity_m_s(t_s)


def _grid_count(period_s: float, target_step_s: float) -> int:
    """Even number of grid steps in ``period_s`` with a step no longer than ``target_step_s``."""
    count = math.ceil(period_s / target_step_s - 1e-9)
    return count + (count % 2)
