"""The sprung mass from the measured heights and bellow pressure: a band-passed force balance.

The estimator's model has the nominal sprung mass, and its body-velocity error grows with the
load's mismatch (through the sensor path, proposed_road, ISO 8608 class B/C at 20 m/s, 500 Hz:
7-9 % at 500 and 600 kg against a 550 kg model, 15-21 % at 450 and 700 kg, 29-38 % at 400 kg;
with the mass identified 4-7 %, 9-13 % and 16-24 %). The body's force balance on the design
model (states are deviations from the static equilibrium)

    m z_s'' = A P - k_s (z_s - z_u) - c (z_s' - z_u') - k_a (z_s - z_u)

is linear in the unknown mass m and pneumatic stiffness k_a. Every measured quantity passes
through the same band-pass H (``scipy.signal.butter``, ``band_low_hz`` .. ``band_high_hz``,
applied with ``scipy.signal.sosfilt`` in blocks of ``block_periods`` samples): below the band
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
        block_periods: samples filtered and fitted together: the fit costs about 0.2 ms, so
            it runs once every so many periods (0.2 s at 500 Hz), not every period.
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
        self._sos = butter(settings.filter_order, [low_hz, min(high_hz, 0.9 * nyquist_hz)],
                           btype="bandpass", fs=1.0 / dt_s, output="sos")
        self._unit_state = sosfilt_zi(self._sos)
        # The start's regressors: H's step and impulse responses from rest (the latter over
        # dt, an acceleration-like scale), until the slower of the two has faded.
        transient = round(min(_START_TRANSIENT_CYCLES / low_hz, _START_TRANSIENT_MAX_S) / dt_s)
        impulse = np.zeros(transient)
        impulse[0] = 1.0
        self._start_regressors = np.stack([sosfilt(self._sos, np.ones(transient)),
                                           sosfilt(self._sos, impulse) / dt_s])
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
        self._buffer: list[tuple[float, float, float]] = []
        # Disabled: blocks never fill, so nothing is ever fitted.
        self._block_periods = settings.block_periods if settings.enabled else 0
        # Forgetting weights of a block's samples, oldest first.
        self._weights = self._forgetting ** np.arange(settings.block_periods - 1, -1, -1)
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
        self._buffer.clear()
        self._settling_samples = round(self.settings.settling_time_s / self.dt_s)
        self._filter_state: np.ndarray | None = None
        self._tail: np.ndarray | None = None
        self._samples_since_start = 0
        self._information = np.zeros((4, 4))
        self._vector = np.zeros(4)
        self._prior_vector = self._prior_information @ np.array([self.mass_kg, 0.0, 0.0, 0.0])

    def update(self, body_height_m: float, wheel_height_m: float, pressure_pa: float) -> None:
        """Take one sample (m, m, Pa deviation from static); every ``block_periods`` samples
        the estimate moves (:attr:`mass_kg`, :attr:`stiffness_n_m`)."""
        buffer = self._buffer
        buffer.append((body_height_m, body_height_m - wheel_height_m, pressure_pa))
        if len(buffer) == self._block_periods:
            block = np.array(buffer)
            buffer.clear()
            self._fit_block(block)

    def _fit_block(self, block: np.ndarray) -> None:
        if self._filter_state is None:  # start the filters in steady state on the first sample
            self._filter_state = self._unit_state[:, :, np.newaxis] * block[0]
        filtered, self._filter_state = sosfilt(self._sos, block, axis=0, zi=self._filter_state)
        if not np.all(np.isfinite(filtered)):
            self.reset()
            return
        # Heights and deflections with the previous block's last two samples for the
        # central differences; the fit is taken at the middle sample of each triple.
        # Sample number (since the start) of the first triple's middle sample.
        first_middle = self._samples_since_start + (1 if self._tail is None else -1)
        self._samples_since_start += len(block)
        joined = filtered if self._tail is None else np.vstack([self._tail, filtered])
        self._tail = joined[-2:].copy()
        if len(joined) < 3:
            return
        dt = self.dt_s
        body, deflection, pressure = joined[:, 0], joined[:, 1], joined[:, 2]
        acceleration = (body[2:] - 2.0 * body[1:-1] + body[:-2]) / (dt * dt)
        deflection_rate = (deflection[2:] - deflection[:-2]) / (2.0 * dt)
        middle = deflection[1:-1]
        force = (self._area_m2 * pressure[1:-1] - self._stiffness_n_m * middle
                 - self._damping_n_s_m * deflection_rate)
        weights = self._weights[-len(force):]
        if self._settling_samples > 0:  # the block's first samples are still settling
            settling = min(self._settling_samples, len(force))
            self._settling_samples -= len(block)
            if settling == len(force):
                return  # nothing to fit: the estimate stays exactly what it was
            weights = weights.copy()
            weights[:settling] = 0.0
        start = np.zeros((2, len(force)))
        transient = self._start_regressors[:, first_middle:first_middle + len(force)]
        start[:, :transient.shape[1]] = transient
        regressors = np.vstack([acceleration, middle, start])
        decay = self._forgetting ** len(force)
        weighted = regressors * weights
        self._information = decay * self._information + weighted @ regressors.T
        self._vector = decay * self._vector + weighted @ force
        mass_kg, stiffness_n_m, _, _ = np.linalg.solve(
            self._information + self._prior_information, self._vector + self._prior_vector)
        low, high = self.settings.minimum_mass_ratio, self.settings.maximum_mass_ratio
        nominal = self.nominal_mass_kg
        self.mass_kg = float(min(max(mass_kg, low * nominal), high * nominal))
        self.correction = nominal / self.mass_kg - 1.0
        self.stiffness_n_m = float(stiffness_n_m)
