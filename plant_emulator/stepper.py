"""The one plant stepper: state, RK4 under a held command, divergence guard and recorded rows.

Both the offline closed loop (:func:`pneusus_hil.sim.closed_loop.run_closed_loop`) and the
emulator process (:class:`plant_emulator.core.EmulatorCore`) advance the plant through a
:class:`PlantStepper`, so they integrate, record and detect divergence in exactly the same way.
The plant is the scenario's (:func:`plant_emulator.plants.make_plant`: the paper plant or the
physical corner), used only through :class:`plant_emulator.plants.SteppedPlant`.

Per period k (plant time t_k = k * period_s): :meth:`PlantStepper.check` tells whether the state
at t_k is still sane (finite and inside the plant's ``runaway_limits``); :meth:`PlantStepper.
advance` records row k and integrates the plant over [t_k, t_k+1] with ``substeps`` RK4 steps
under the voltage the valve executes (a faulty valve may execute another one). An overflow
during integration ends the run with its time, never an exception.

Row k holds :data:`PLANT_COLUMNS` for every plant: the time, the controllers' *design-model
state* of the true state at t_k (heights, velocities and ``bellow_pressure_pa``, the bellow
pressure's deviation from the static pressure of the true load m_s(t_k): the paper plant's
P_as; for the physical corner P - P_static(m_s(t_k)) at the design ride height), the derived
quantities and the voltage as commanded; then the plant's ``extra_columns`` (the physical
corner: gauge pressure, air mass, spool position, polytropic constant, so the row holds its
whole state). For the paper plant the row is the state itself, as before.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from typing import Any

import numpy as np

from plant_emulator.integrator import rk4_hold, substeps_for
from plant_emulator.model import QuarterCar
from plant_emulator.plants import SteppedPlant, make_plant
from plant_emulator.scenario import PlantScenario

#: Columns every run records, in SI units, in this order (then the plant's extra columns).
PLANT_COLUMNS: tuple[str, ...] = (
    "time_s",
    "body_height_m",
    "body_velocity_m_s",
    "wheel_height_m",
    "wheel_velocity_m_s",
    "bellow_pressure_pa",
    "road_height_m",
    "sprung_mass_kg",
    "body_acceleration_m_s2",
    "relative_suspension_deflection",
    "relative_tire_force",
    "valve_voltage_v",
)

_BEFORE_VOLTAGE = len(PLANT_COLUMNS) - 2
"""Columns of a row between its time and its voltage (the design state and the derived ones)."""

#: The paper plant's divergence limits (m, m/s, m, m/s, Pa); every plant has its own
#: ``runaway_limits``.
RUNAWAY_LIMITS: tuple[float, ...] = QuarterCar.runaway_limits


_NAN_ROW = array("d", [math.nan])


def state_is_sane(state: Sequence[float], limits: Sequence[float] = RUNAWAY_LIMITS) -> bool:
    """True when every state is finite and inside ``limits`` (default: the paper plant's; one
    limit per state, which :class:`PlantStepper` checks once)."""
    # abs(value) < limit is False for NaN and for infinities: finite and inside in one test.
    # Compiled, all() of a generator is a loop comparing C doubles (about 0.1 us a period,
    # against 0.8 us for the map() that was the fastest form interpreted).
    return all(abs(state[index]) < limits[index] for index in range(len(limits)))


class PlantStepper:
    """The plant of ``scenario`` advanced one control period of ``period_s`` (s) at a time.

    Args:
        scenario: plant, road, load profile, initial state, duration and maximum RK4 step.
        period_s: control period in s; the command is held over each period.
        duration_s: simulated time in s (default: the scenario's); the run has
            ``round(duration_s / period_s) + 1`` rows, the last one at t = duration_s.
    """

    def __init__(
        self, scenario: PlantScenario, period_s: float, duration_s: float | None = None
    ) -> None:
        if not (math.isfinite(period_s) and 0.0 < period_s <= 1.0):
            raise ValueError(f"the period must be in (0, 1] s, not {period_s!r}")
        self.scenario = scenario
        self.period_s = period_s
        self.duration_s = scenario.duration_s if duration_s is None else duration_s
        self.step_count = round(self.duration_s / period_s) + 1
        self.substeps = substeps_for(period_s, scenario.maximum_plant_step_s)
        self.plant: SteppedPlant = make_plant(scenario, period_s)
        self.state: tuple[float, ...] = self.plant.initial_state(scenario.initial_state)
        self._runaway_limits: tuple[float, ...] = tuple(self.plant.runaway_limits)
        if len(self._runaway_limits) != len(self.state):
            raise ValueError(f"{len(self._runaway_limits)} runaway limits for "
                             f"{len(self.state)} states")
        self.index = 0
        self.divergence_time_s: float | None = None
        self.divergence_reason = ""
        self.columns: tuple[str, ...] = (*PLANT_COLUMNS, *self.plant.extra_columns)
        """The recorded columns: :data:`PLANT_COLUMNS`, then the plant's extra ones."""
        # Each column is a preallocated array("d") written one float at a time (a C double
        # store, several times cheaper than a numpy scalar assignment), read through a numpy
        # view of the same memory: column_buffer() readers see every new row, as before.
        self._column_list = [array("d", _NAN_ROW) * self.step_count for _ in self.columns]
        self._columns = {name: np.frombuffer(buffer, dtype=np.float64)
                         for name, buffer in zip(self.columns, self._column_list, strict=True)}
        make_period = getattr(self.plant, "period_function", None)
        self._period = None if make_period is None else make_period(period_s, self.substeps)
        """The plant's compiled period (row values and RK4 in one call), where it has one:
        ``f(t_s, *state, u)`` -> (the state after the period, then the row's values between
        its time and its voltage, then the extra columns' values)."""

    @property
    def t_s(self) -> float:
        """Plant time t_k = k * period_s in s of the current state."""
        return self.index * self.period_s

    @property
    def finished(self) -> bool:
        """True when every row is recorded or the plant diverged."""
        return self.index >= self.step_count or self.divergence_time_s is not None

    def check(self) -> bool:
        """False (and the divergence recorded) when the current state is not sane."""
        if self.divergence_time_s is None and not state_is_sane(self.state,
                                                                 self._runaway_limits):
            self.diverge(self.t_s, "plant state non-finite or runaway")
        return self.divergence_time_s is None

    def diverge(self, t_s: float, reason: str) -> None:
        """End the run at ``t_s`` for ``reason`` (the first divergence is kept)."""
        if self.divergence_time_s is None:
            self.divergence_time_s = t_s
            self.divergence_reason = reason

    def advance(self, voltage_v: float, executed_voltage_v: float | None = None) -> None:
        """Record row k with ``voltage_v`` and integrate one period under the executed voltage
        (default: ``voltage_v``)."""
        if self.finished:
            raise RuntimeError("the run is finished; no further period to advance")
        t_s = self.index * self.period_s
        executed = voltage_v if executed_voltage_v is None else executed_voltage_v
        if self._period is not None:
            try:
                values = self._period(t_s, *self.state, executed)
            except (ArithmeticError, ValueError):
                pass  # the generic path below raises or diverges exactly as it always has
            else:
                # (the state after the period, then row k without its time and voltage), written
                # into the columns in place: the same values as _record() of the whole row
                # (compiled: the row's index boxed once and the period's floats passed on as
                # the objects they are, instead of a new int and a new float per column)
                n = len(self.state)
                index = self.index
                row: Any = index
                cells: Any = values
                columns = self._column_list
                columns[0][row] = t_s
                voltage_column = 1 + _BEFORE_VOLTAGE
                for column in range(1, voltage_column):
                    columns[column][row] = cells[n + column - 1]
                columns[voltage_column][row] = voltage_v
                for column in range(voltage_column + 1, len(columns)):
                    columns[column][row] = cells[n + column - 2]
                self.index = index + 1
                self.state = values[:n]
                return
        state = self.state
        plant = self.plant
        derived = plant.outputs(t_s, state)
        self._record((
            t_s,
            *plant.design_state(t_s, state),
            derived.road_height_m,
            derived.sprung_mass_kg,
            derived.body_acceleration_m_s2,
            derived.relative_suspension_deflection,
            derived.relative_tire_force,
            voltage_v,
            *plant.extra_values(t_s, state),
        ))
        try:
            self.state = rk4_hold(
                self.plant.derivative, t_s, state, executed, self.period_s, self.substeps
            )
        except (ArithmeticError, ValueError):
            self.diverge(t_s + self.period_s, "plant integration overflowed")

    def _record(self, row: tuple[float, ...]) -> None:
        """Write ``row`` as row :attr:`index` and move on to the next one."""
        index = self.index
        for column, value in zip(self._column_list, row, strict=True):
            column[index] = value
        self.index = index + 1

    def latest_row(self) -> dict[str, float]:
        """The last recorded row by column name (NaN before the first one)."""
        index = self.index - 1
        return {
            name: (float(values[index]) if index >= 0 else math.nan)
            for name, values in self._columns.items()
        }

    def column_buffer(self, name: str) -> np.ndarray:
        """The whole preallocated array of one column (rows from :attr:`index` on are NaN):
        a reader that keeps it sees every later row without another look-up."""
        return self._columns[name]

    def column(self, name: str) -> np.ndarray:
        """The recorded values of one column so far (a view, SI units)."""
        return self._columns[name][: self.index]

    def sensor_reading(self) -> tuple[float, float, float]:
        """What the corner's sensors read at :attr:`t_s` (body height m, wheel height m, bellow
        gauge pressure Pa): the plant's :meth:`~plant_emulator.plants.SteppedPlant.
        sensor_reading` of the current state."""
        return self.plant.sensor_reading(self.t_s, self.state)

    def series(self) -> dict[str, np.ndarray]:
        """Every recorded column so far (copies), in :attr:`columns` order."""
        return {name: values[: self.index].copy() for name, values in self._columns.items()}
