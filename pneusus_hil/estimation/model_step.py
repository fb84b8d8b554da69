"""One sample period's filter tables and one filter's step, for :mod:`pneusus_hil.estimation.
model_based` (whose module docstring explains the filter).

:class:`StepTables` holds every road level's design (:func:`~pneusus_hil.estimation.
model_design.design_filter`) for one sample period in the form the step uses, plus the
per-period constants the estimator derives from its settings; :class:`FilterState` is one
filter's augmented state and its measured heights' lag chains, advanced by
:meth:`FilterState.step` (predict, correct, keep). Both are internal to the estimator; they are
a module of their own so that the estimator's module stays about what it does with them.
"""

from __future__ import annotations

import math

import numpy as np

from pneusus_hil.estimation.model_design import (
    BODY_HEIGHT,
    EXCESS_FORCE,
    RAW_BODY,
    RAW_WHEEL,
    WHEEL_HEIGHT,
    ModelBasedEstimatorSettings,
    design_filter,
    discretise,
)


class StepTables:
    """Every level's :class:`FilterDesign` for one sample period, in the form the step uses."""

    def __init__(self, settings: ModelBasedEstimatorSettings, dt_s: float) -> None:
        start = settings.start_level
        discrete = discretise(settings, dt_s)
        self.designs = tuple(
            design_filter(settings, dt_s, intensity, level == start, discretisation=discrete)
            for level, intensity in enumerate(settings.road_intensities_m2_s)
        )
        first = self.designs[0]
        #: [transition | input]: advances (state, bellow force, stiffness force, known body
        #: acceleration).
        self.step_matrix = np.hstack([first.transition, first.input])
        self.gains = tuple(design.gain for design in self.designs)
        #: The same for a saturated pressure sensor (the force beyond it estimated too).
        self.saturated_gains = tuple(
            design_filter(settings, dt_s, intensity, False, True, discrete).gain
            for intensity in settings.road_intensities_m2_s
        )
        self.acquisition = self.designs[start].acquisition_gains
        self.output_index = tuple(int(np.flatnonzero(row)[-1]) for row in first.filtered_output)
        self.lags = first.lag_coefficient
        self.sensitivity_s = first.wheel_innovation_sensitivity_s
        self.adaptation_weight = 1.0 - math.exp(-dt_s / settings.road_adaptation_time_s)
        self.onset_weight = 1.0 - math.exp(-dt_s / settings.road_onset_time_s)
        self.adaptation_delay_steps = round(settings.road_adaptation_delay_s / dt_s)
        self.blend = 1.0 - math.exp(-settings.height_blend_bandwidth_rad_s * dt_s)
        #: Periods the saturated mode holds after the last saturated sample.
        self.saturated_hold_steps = round(settings.saturated_hold_s / dt_s)
        #: The stiffness identification's forgetting factor per period and its floor.
        self.forgetting = math.exp(-dt_s / settings.stiffness_forgetting_time_s)
        self.information_floor = ((settings.stiffness_minimum_deflection_m
                                   / settings.sprung_mass_kg) ** 2 / (1.0 - self.forgetting))
        #: The design period (s) these tables are for (the step's cache key).
        self.dt_s = dt_s
        self.noise_sensitivity = self._noise_sensitivity(settings)

    def _noise_sensitivity(self, settings: ModelBasedEstimatorSettings) -> float:
        """E[nu^2] / sigma^2: what white noise of variance sigma^2 on both measured heights
        adds to the smooth level's raw wheel-height prediction error nu, the noise itself
        (1) plus what the filter's own response to it puts into the prediction (the sum of
        the squared impulse responses from each height's noise to nu, over 1 s: the slowest
        error pole, about 16 rad/s, has decayed by e^-16 there)."""
        order = settings.filter_order
        size = self.step_matrix.shape[0]
        total = 0.0
        for channel in (0, 1):
            probe = FilterState(np.zeros(size + 3), [[0.0] * order, [0.0] * order])
            for step in range(max(1, round(1.0 / self.dt_s))):
                impulse = 1.0 if step == 0 else 0.0
                heights = (impulse, 0.0) if channel == 0 else (0.0, impulse)
                _, error = probe.step(self, self.gains[0], heights, 0.0, 0.0, False)
                total += 0.0 if error is None else error * error
        return total


class FilterState:
    """One filter's state: the augmented state (plus two input slots) and the measured
    heights' lag chains."""

    __slots__ = ("chains", "extended")

    def __init__(self, extended: np.ndarray, chains: list[list[float]]) -> None:
        self.extended = extended
        self.chains = chains

    def copy(self) -> FilterState:
        return FilterState(self.extended.copy(), [list(chain) for chain in self.chains])

    def step(self, tables: StepTables, gain: np.ndarray,
             heights: tuple[float | None, float | None], bellow_n: float,
             stiffness_force_n: float, saturated: bool,
             body_acceleration_m_s2: float = 0.0) -> tuple[list[float] | None, float | None]:
        """Predict one period, correct and keep the result; returns the corrected state as
        floats (None, and nothing kept, if it is not finite) and the raw wheel height's
        prediction error (None without a wheel sample). Without ``saturated`` the force
        beyond the pressure sensor's range is 0. ``body_acceleration_m_s2`` is a known
        acceleration of the body over the period (the identified mass's correction);
        ``stiffness_force_n`` the identified k_a's force over it (N), k_a times the measured
        deflection: an input, not a feedback of this filter's own state, so that the filter's
        error dynamics stay those its gain was designed for whatever k_a is."""
        extended = self.extended
        extended[-3] = bellow_n
        extended[-2] = stiffness_force_n
        extended[-1] = body_acceleration_m_s2
        # ndarray.dot, not @: the same product, a third of the call overhead on 17 x 19.
        predicted = tables.step_matrix.dot(extended)
        values = predicted.tolist()
        lags = tables.lags
        output_index = tables.output_index
        innovations = [0.0, 0.0, 0.0, 0.0]
        for channel, position in enumerate((BODY_HEIGHT, WHEEL_HEIGHT)):
            height = heights[channel]
            prediction = values[position]
            filtered = prediction if height is None else height
            lag = lags[channel]
            chain = self.chains[channel]
            for stage, value in enumerate(chain):
                filtered = chain[stage] = lag * value + (1.0 - lag) * filtered
            innovations[channel] = filtered - values[output_index[channel]]
            if height is not None:
                innovations[RAW_BODY + channel] = height - prediction
        corrected = predicted + gain.dot(innovations)
        if not saturated:
            corrected[EXCESS_FORCE] = 0.0
        values = corrected.tolist()
        if not math.isfinite(sum(values)):
            return None, None
        extended[:-3] = corrected
        return values, None if heights[1] is None else innovations[RAW_WHEEL]
