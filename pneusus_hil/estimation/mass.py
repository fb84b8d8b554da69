"""The sprung mass from the measured heights and bellow pressure: a band-passed force balance.

The estimator's model has the nominal sprung mass, and its body-velocity error grows with the
load's mismatch (through the sensor path, proposed_road, ISO 8608 class B/C at 20 m/s, 500 Hz:
7-9 % at 500 and 600 kg against a 550 kg model, 15-21 % at 450 and 700 kg, 29-38 % at 400 kg;
with the mass identified 4-7 %, 9-13 % and 16-24 %). The body's force balance on the design
model (states are deviations from the static equilibrium)

    m z_s'' = A P - k_s (z_s - z_u) - c (z_s' - z_u') - k_a (z_s - z_u)

is linear in the unknown mass m and pneumatic stiffness k_a. Every measured quantity passes
through the same band-pass H (``scipy.signal.butter``, ``band_low_hz`` .. ``band_high_hz``,
applied sample by sample in scipy's direct form II transposed; the estimate moves once every
``block_periods`` samples): below the band
it removes the static offsets and drift the deviation model does not hold, above it the wheel
hop and the height quantisation that the second difference would amplify. H commutes with the linear
operators, so

    H[A P - k_s d - c d'] = m (H[z_s])'' + k_a H[d],         d = z_s - z_u,

with (H[z_s])'' and H[d]' the central differences of the filtered signals. A recursive least
squares with forgetting time ``forgetting_time_s`` fits (m, k_a), regularised towards the prior
(the nominal mass, after a restart the present estimate) and k_a = 0 with the information of
``minimum_acceleration_m_s2`` and ``minimum_deflection_m`` RMS over the forgetting time, so
without excitation the estimate stays where it is; it is bounded to ``minimum_mass_ratio`` ..
``maximum_mass_ratio`` times the nominal one.

The start. The filters start on every (re)start as if each signal had been constant at its
first sample before, so the filtered signals are H applied to (x - x(0)) from the start on.
The balance of those deviations is the one above plus two terms the start adds: the net force
of the first sample (f0 = A P(0) - (k_s + k_a) d(0), constant: not zero unless the car started
at rest) through H's step response s, and the first sample's velocity (the central differences
at the first sample see it as an impulse) through H's impulse response h. Both are fitted as
two more unknowns of the same least squares, with s and h as their regressors (computed once
from the filter); they fade with the band-pass's transient, so the mass is fitted from the
first block on instead of after waiting for the transient (a displaced release, the paper
scenario's 5 cm, fitted 275 kg and k_a = -11.5 kN/m in its first second without them). Only
the first ``settling_time_s`` after a (re)start (default 0.1 s, the discrete edge) are
filtered but not fitted.

Pure: no clock, no I/O; the sample period is fixed at construction.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from mypy_extensions import mypyc_attr
from scipy.signal import butter, sosfilt, sosfilt_zi

from pneusus_hil.config import boolean, replace_numbers
from pneusus_hil.errors import ConfigError

_START_TRANSIENT_CYCLES = 10.0
"""Length of the start's regressors in periods of the band's low edge (its transient has
faded to well below 1e-3 of its peak by then)."""
_START_TRANSIENT_MAX_S = 120.0
"""Upper bound of that length in s (a band edge far below 0.1 Hz)."""
_START_PRIOR_INFORMATION = 1e-9
"""Regularisation of the two start unknowns: next to nothing (they are free), enough to keep
the normal equations regular once their regressors have faded."""

_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "band_low_hz": (1e-3, 100.0),
    "band_high_hz": (1e-2, 1000.0),
    "filter_order": (1, 6),
    "forgetting_time_s": (1e-2, 1e4),
    "block_periods": (1, 1000),
    "settling_time_s": (0.0, 100.0),
    "minimum_acceleration_m_s2": (1e-9, 100.0),
    "minimum_deflection_m": (1e-9, 1.0),
    "minimum_mass_ratio": (0.05, 1.0),
    "maximum_mass_ratio": (1.0, 20.0),
    "correction_time_s": (0.0, 100.0),
}


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class MassIdentificationSettings:
    """How the sprung mass is identified (SI; ``[estimator.mass]`` in the daemon's config).

    Attributes:
        enabled: identify the mass (off: the nominal mass for ever, as before).
        band_low_hz, band_high_hz: edges of the band-pass in Hz.
        filter_order: order of the Butterworth band-pass (per edge). The fit takes the second
            difference of the filtered body height, which raises white height noise by
            f^2: at order 2 the high edge's f^-2 only cancels that, so the noise passes up to
            the Nyquist frequency and biases the mass low (errors in the regressor; on the
            physical corner's 0.1 mm noise a 550 kg car at rest on a flat road drifted to
            414 kg in 20 s, 537 kg at order 3, 542 kg at 4).
        forgetting_time_s: time constant of the least squares' forgetting, s.
        block_periods: samples after which the estimate moves (one 4 x 4 solve; 0.2 s at
            500 Hz); every sample is filtered and added to the fit when it comes.
        settling_time_s: time after a (re)start whose samples are filtered but not fitted
            (the start's own transient is fitted, see the module's docstring; 1.5 s before
            that was, which delayed a light car's mass by about 2 s).
        minimum_acceleration_m_s2: RMS band-passed body acceleration below which the estimate
            is held near the nominal mass (the regularisation's weight).
        minimum_deflection_m: the same for the band-passed deflection and k_a.
        minimum_mass_ratio, maximum_mass_ratio: bounds of the estimate over the nominal mass.
        correction_time_s: time constant in s with which the estimator's model follows the
            estimate (it moves once a block; a step would reach the controller). 0.3 s
            reached a light car's mass sooner (300 kg, class B at 15 m/s, proposed_road
            through the sensor path: Wk -10 -> -14 % against passive) but followed the paper
            scenario's load swing too eagerly: its saturated share left the 10 % band of the
            full-state run (tests/sim/test_sensor_path.py), so 1 s stays.
    """

    enabled: bool = True
    band_low_hz: float = 0.5
    band_high_hz: float = 4.0
    filter_order: int = 4
    forgetting_time_s: float = 4.0
    block_periods: int = 100
    settling_time_s: float = 0.1
    minimum_acceleration_m_s2: float = 0.05
    minimum_deflection_m: float = 0.001
    minimum_mass_ratio: float = 0.5
    maximum_mass_ratio: float = 2.0
    correction_time_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.band_low_hz < self.band_high_hz:
            raise ValueError(
                f"the band must rise: {self.band_low_hz!r} .. {self.band_high_hz!r} Hz")
        if not self.minimum_mass_ratio <= 1.0 <= self.maximum_mass_ratio:
            raise ValueError("the mass ratio bounds must hold the nominal mass (1)")

    @classmethod
    def from_table(cls, values: Mapping[str, Any], prefix: str = "estimator.mass.",
                   source: str | None = None) -> MassIdentificationSettings:
        """``[estimator.mass]``: unknown fields and out-of-range values are ConfigErrors
        naming the field."""
        values = dict(values)
        base = cls()
        if "enabled" in values:
            base = dataclasses.replace(
                base, enabled=boolean(values.pop("enabled"), f"{prefix}enabled", source))
        try:
            return replace_numbers(base, values, prefix, source, _BOUNDS)
        except ConfigError:
            raise
        except ValueError as error:  # a combination rejected by __post_init__
            raise ConfigError(prefix.rstrip("."), dict(values), str(error), source) from None


class MassIdentifier:
    """Recursive least squares of (m, k_a) on the band-passed body force balance.

    Every sample is filtered and its triple's products added to the normal equations at
    once (a few dozen float operations); every ``block_periods`` samples the estimate moves
    (one 4 x 4 solve). Filtering and accumulating a whole block at its end instead cost
    0.25-0.45 ms once a block, the estimator's p99.

    Args:
        settings: see :class:`MassIdentificationSettings`.
        nominal_mass_kg: the model's sprung mass (the prior), kg.
        stiffness_n_m: the model's suspension stiffness k_s, N/m.
        damping_n_s_m: the model's suspension damping c, N s/m.
        bellow_area_m2: A, m^2.
        dt_s: the sample period, s.
    """

    def __init__(self, settings: MassIdentificationSettings, nominal_mass_kg: float,
                 stiffness_n_m: float, damping_n_s_m: float, bellow_area_m2: float,
                 dt_s: float) -> None:
        self.settings = settings
        self.nominal_mass_kg = nominal_mass_kg
        self._stiffness_n_m = stiffness_n_m
        self._damping_n_s_m = damping_n_s_m
        self._area_m2 = bellow_area_m2
        self.dt_s = dt_s
        nyquist_hz = 0.5 / dt_s
        low_hz, high_hz = settings.band_low_hz, settings.band_high_hz
        sos = butter(settings.filter_order, [low_hz, min(high_hz, 0.9 * nyquist_hz)],
                     btype="bandpass", fs=1.0 / dt_s, output="sos")
        #: The band-pass's sections as (b0, b1, b2, a1, a2), a0 = 1 (scipy's sos rows).
        self._sections: list[tuple[float, float, float, float, float]] = [
            (float(row[0]), float(row[1]), float(row[2]), float(row[4]), float(row[5]))
            for row in sos]
        #: The sections' states (two each, in order) for a unit constant input in steady
        #: state (sosfilt_zi).
        self._unit_state: list[float] = [float(value) for row in sosfilt_zi(sos) for value in row]
        #: Middle samples up to this number since a start are not fitted (the settling).
        self._settling_samples = round(settings.settling_time_s / dt_s)
        # The start's regressors: H's step and impulse responses from rest (the latter over
        # dt, an acceleration-like scale), until the slower of the two has faded.
        transient = round(min(_START_TRANSIENT_CYCLES / low_hz, _START_TRANSIENT_MAX_S) / dt_s)
        impulse = np.zeros(transient)
        impulse[0] = 1.0
        self._start_step: list[float] = sosfilt(sos, np.ones(transient)).tolist()
        self._start_impulse: list[float] = (sosfilt(sos, impulse) / dt_s).tolist()
        self._forgetting = math.exp(-dt_s / settings.forgetting_time_s)
        #: Per-sample weight of the estimator model's first-order follow of the estimate.
        self.smoothing = (1.0 - math.exp(-dt_s / settings.correction_time_s)
                          if settings.correction_time_s > 0.0 else 1.0)
        window = 1.0 / (1.0 - self._forgetting)
        self._prior_information = np.diag([
            settings.minimum_acceleration_m_s2**2 * window,
            settings.minimum_deflection_m**2 * window,
            _START_PRIOR_INFORMATION,
            _START_PRIOR_INFORMATION,
        ])
        # Disabled: update takes no sample, so nothing is ever fitted.
        self._block_periods = settings.block_periods if settings.enabled else 0
        self.reset()

    def reset(self) -> None:
        """Forget everything: the nominal mass again, the filters restart on the next sample."""
        self.mass_kg = self.nominal_mass_kg
        self.stiffness_n_m = 0.0
        #: m_nom / mass_kg - 1: what a nominal-mass model's body acceleration is short by.
        self.correction = 0.0
        self.restart()

    def restart(self) -> None:
        """Start the fit afresh from the next sample, with the present estimate as its prior:
        the signals jump at an estimator restart (a gap, an engagement) and the band-pass must
        settle again, but the load has not changed. Before anything was fitted this is
        :meth:`reset`'s state exactly, so a restart before the first fit changes nothing."""
        #: Whether a triple of the present block was fitted.
        self._block_fitted = False
        #: Per signal (body height, deflection, pressure), per section: the filter's state.
        self._filter_state: list[list[float]] = []
        #: The previous two filtered samples (older first), as (body, deflection, pressure).
        self._tail: list[tuple[float, float, float]] = []
        self._samples_since_start = 0
        #: The normal equations' upper triangle (row-major: 00 01 02 03 11 12 13 22 23 33)
        #: and right-hand side.
        self._information: list[float] = [0.0] * 10
        self._vector: list[float] = [0.0] * 4
        self._prior_vector = self._prior_information @ np.array([self.mass_kg, 0.0, 0.0, 0.0])

    def update(self, body_height_m: float, wheel_height_m: float, pressure_pa: float) -> None:
        """Take one sample (m, m, Pa deviation from static); every ``block_periods`` samples
        the estimate moves (:attr:`mass_kg`, :attr:`stiffness_n_m`)."""
        if not self._block_periods:
            return
        sample = (body_height_m, body_height_m - wheel_height_m, pressure_pa)
        if not self._filter_state:  # start the filters in steady state on the first sample
            self._filter_state = [[value * state for state in self._unit_state]
                                  for value in sample]
        body = self._filtered(0, sample[0])
        deflection = self._filtered(1, sample[1])
        pressure = self._filtered(2, sample[2])
        if not math.isfinite(body + deflection + pressure):
            self.reset()
            return
        tail = self._tail
        if len(tail) == 2:
            self._add_triple(tail[0], tail[1], (body, deflection, pressure))
            tail[0] = tail[1]
            tail[1] = (body, deflection, pressure)
        else:
            tail.append((body, deflection, pressure))
        self._samples_since_start += 1
        if self._samples_since_start % self._block_periods == 0:  # blocks count from a start
            self._end_block()

    def _filtered(self, signal: int, value: float) -> float:
        """``value`` through the band-pass of ``signal`` (direct form II transposed, as
        scipy's sosfilt)."""
        state = self._filter_state[signal]
        for index, (b0, b1, b2, a1, a2) in enumerate(self._sections):
            first, second = state[2 * index], state[2 * index + 1]
            output = b0 * value + first
            state[2 * index] = b1 * value - a1 * output + second
            state[2 * index + 1] = b2 * value - a2 * output
            value = output
        return value

    def _add_triple(self, older: tuple[float, float, float],
                    middle: tuple[float, float, float],
                    newer: tuple[float, float, float]) -> None:
        """The balance at the middle sample of three filtered samples into the normal
        equations, after the forgetting of one sample (not while the start settles)."""
        position = self._samples_since_start - 1  # the middle sample's number since the start
        if position <= self._settling_samples:  # settling: nothing fitted, nothing forgotten
            return
        self._block_fitted = True
        dt = self.dt_s
        acceleration = (newer[0] - 2.0 * middle[0] + older[0]) / (dt * dt)
        deflection = middle[1]
        deflection_rate = (newer[1] - older[1]) / (2.0 * dt)
        force = (self._area_m2 * middle[2] - self._stiffness_n_m * deflection
                 - self._damping_n_s_m * deflection_rate)
        step = self._start_step[position] if position < len(self._start_step) else 0.0
        impulse = self._start_impulse[position] if position < len(self._start_impulse) else 0.0
        forgetting = self._forgetting
        information, vector = self._information, self._vector
        # regressor (acceleration, deflection, step, impulse), written out: a loop over a
        # tuple indexed by a variable is a generic (slow) operation when compiled
        information[0] = forgetting * information[0] + acceleration * acceleration
        information[1] = forgetting * information[1] + acceleration * deflection
        information[2] = forgetting * information[2] + acceleration * step
        information[3] = forgetting * information[3] + acceleration * impulse
        information[4] = forgetting * information[4] + deflection * deflection
        information[5] = forgetting * information[5] + deflection * step
        information[6] = forgetting * information[6] + deflection * impulse
        information[7] = forgetting * information[7] + step * step
        information[8] = forgetting * information[8] + step * impulse
        information[9] = forgetting * information[9] + impulse * impulse
        vector[0] = forgetting * vector[0] + acceleration * force
        vector[1] = forgetting * vector[1] + deflection * force
        vector[2] = forgetting * vector[2] + step * force
        vector[3] = forgetting * vector[3] + impulse * force

    def _end_block(self) -> None:
        """Move the estimate: solve the normal equations with the prior."""
        fitted = self._block_fitted
        self._block_fitted = False
        if not fitted:
            return  # nothing fitted in this block: the estimate stays exactly what it was
        i = self._information
        information = np.array([[i[0], i[1], i[2], i[3]],
                                [i[1], i[4], i[5], i[6]],
                                [i[2], i[5], i[7], i[8]],
                                [i[3], i[6], i[8], i[9]]])
        mass_kg, stiffness_n_m, _, _ = np.linalg.solve(
            information + self._prior_information, np.array(self._vector) + self._prior_vector)
        low, high = self.settings.minimum_mass_ratio, self.settings.maximum_mass_ratio
        nominal = self.nominal_mass_kg
        self.mass_kg = float(min(max(mass_kg, low * nominal), high * nominal))
        self.correction = nominal / self.mass_kg - 1.0
        self.stiffness_n_m = float(stiffness_n_m)
