"""Sensor lag and noise of the physical plant, stepped once per sample outside the ODE.

Each channel (body height m, wheel height m, GAUGE bellow pressure P - P_atm in Pa) is a
first-order low-pass of -3 dB bandwidth f (time constant tau = 1 / (2 pi f)) followed by white
Gaussian noise::

    y_k = y_(k-1) + (1 - exp(-dt / tau)) (x_k - y_(k-1))        (exact for x held over dt)
    reading_k = y_k + n_k,  n_k ~ N(0, sigma^2) from random.Random(seed)

The filter is initialised on the first true sample (a sensor at rest reads the truth at once),
so a corner at rest reads 0 m, 0 m and its static gauge pressure plus noise. Keeping this out
of the ODE leaves the plant at six states and its right-hand side noise free (and symbolic).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

from plant_emulator.physical_parameters import SensorParameters


class SensorModel:
    """Three lagged, noisy sensor channels; call :meth:`sample` once per control period."""

    def __init__(self, parameters: SensorParameters) -> None:
        self.parameters = parameters
        p = parameters
        self._time_constants_s = (
            1.0 / (2.0 * math.pi * p.height_bandwidth_hz),
            1.0 / (2.0 * math.pi * p.height_bandwidth_hz),
            1.0 / (2.0 * math.pi * p.pressure_bandwidth_hz),
        )
        self._noise_std = (p.height_noise_std_m, p.height_noise_std_m, p.pressure_noise_std_pa)
        self.reset()

    def reset(self) -> None:
        """Forget the filter state and restart the noise sequence from the seed."""
        self._random = random.Random(self.parameters.seed)
        self._filtered: list[float] | None = None
        self._gains: tuple[float, ...] = ()
        self._gain_period_s = -1.0

    def sample(self, true_values: Sequence[float], period_s: float) -> tuple[float, float, float]:
        """Readings (body height m, wheel height m, gauge pressure Pa) of this sample.

        ``true_values`` comes from :meth:`PhysicalQuarterCar.sensor_values`; ``period_s`` is
        the time since the previous sample (ignored on the first one).
        """
        if self._filtered is None:
            self._filtered = [float(value) for value in true_values]
        else:
            if period_s != self._gain_period_s:
                self._gains = tuple(1.0 - math.exp(-period_s / tau)
                                    for tau in self._time_constants_s)
                self._gain_period_s = period_s
            for index, gain in enumerate(self._gains):
                self._filtered[index] += gain * (true_values[index] - self._filtered[index])
        gauss = self._random.gauss
        body, wheel, pressure = (
            value + (gauss(0.0, std) if std > 0.0 else 0.0)
            for value, std in zip(self._filtered, self._noise_std, strict=True)
        )
        return body, wheel, pressure
