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
        #: acceleration), as rows of floats: the step is a few hundred products, which plain
        #: float arithmetic (compiled) does in a fraction of numpy's per-call overhead.
        self.step_rows = _rows(np.hstack([first.transition, first.input]))
        self.gains = tuple(_rows(design.gain) for design in self.designs)
        #: The same for a saturated pressure sensor (the force beyond it estimated too).
        self.saturated_gains = tuple(
            _rows(design_filter(settings, dt_s, intensity, False, True, discrete).gain)
            for intensity in settings.road_intensities_m2_s
        )
        self.acquisition = tuple(_rows(gain) for gain in self.designs[start].acquisition_gains)
        self.output_index = tuple(int(np.flatnonzero(row)[-1]) for row in first.filtered_output)
        self.lags = tuple(float(lag) for lag in first.lag_coefficient)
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
        size = len(self.step_rows)
        total = 0.0
        for channel in (0, 1):
            probe = FilterState([0.0] * (size + 3), [[0.0] * order, [0.0] * order])
            for step in range(max(1, round(1.0 / self.dt_s))):
                impulse = 1.0 if step == 0 else 0.0
                heights = (impulse, 0.0) if channel == 0 else (0.0, impulse)
                _, error = probe.step(self, self.gains[0], heights, 0.0, 0.0, False)
                total += 0.0 if error is None else error * error
        return total


def _rows(matrix: np.ndarray) -> tuple[tuple[float, ...], ...]:
    """``matrix`` as a tuple of rows of Python floats."""
    return tuple(tuple(row) for row in np.asarray(matrix, dtype=float).tolist())


class FilterState:
    """One filter's state: the augmented state (plus two input slots) and the measured
    heights' lag chains."""

    __slots__ = ("chains", "extended")

    def __init__(self, extended: list[float], chains: list[list[float]]) -> None:
        #: The augmented state followed by the three input slots (bellow force, stiffness
        #: force, known body acceleration).
        self.extended = extended
        self.chains = chains

    def copy(self) -> FilterState:
        return FilterState(list(self.extended), [list(chain) for chain in self.chains])

    def step(self, tables: StepTables, gain: tuple[tuple[float, ...], ...],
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
        predicted: list[float] = []
        for row in tables.step_rows:
            total = 0.0
            # rows are as long as ``extended``; mypyc makes a native loop of zip() only
            # without keywords (with strict= it was 4 times slower)
            for coefficient, value in zip(row, extended):  # noqa: B905
                total += coefficient * value
            predicted.append(total)
        lags = tables.lags
        output_index = tables.output_index
        innovations = [0.0, 0.0, 0.0, 0.0]
        for channel in (0, 1):
            position = BODY_HEIGHT if channel == 0 else WHEEL_HEIGHT
            height = heights[channel]
            prediction = predicted[position]
            filtered = prediction if height is None else height
            lag = lags[channel]
            chain = self.chains[channel]
            for stage in range(len(chain)):
                filtered = lag * chain[stage] + (1.0 - lag) * filtered
                chain[stage] = filtered
            innovations[channel] = filtered - predicted[output_index[channel]]
            if height is not None:
                innovations[RAW_BODY + channel] = height - prediction
        first, second, third, fourth = innovations
        corrected: list[float] = []
        for index in range(len(predicted)):
            row = gain[index]
            corrected.append(predicted[index] + (
                row[0] * first + row[1] * second + row[2] * third + row[3] * fourth))
        if not saturated:
            corrected[EXCESS_FORCE] = 0.0
        if not math.isfinite(sum(corrected)):
            return None, None
        extended[:-3] = corrected
        return corrected, None if heights[1] is None else innovations[RAW_WHEEL]
