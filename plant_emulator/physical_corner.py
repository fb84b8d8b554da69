"""The physical corner as the stepper runs it: the physical plant plus its sensors.

:class:`PhysicalCorner` is a :class:`~plant_emulator.physical.PhysicalQuarterCar` (same ODE,
same seven states, so the comfort bound's adapter applies unchanged) that also implements the
stepper's plant interface (:class:`plant_emulator.plants.SteppedPlant`):

* **Design state.** The controllers were designed on the paper's deviation model; what they are
  told under full state (the paper's assumption of perfect knowledge) is
  :meth:`design_state`: the heights and velocities, and the bellow pressure as the deviation
  from the static pressure of the *true* load m_s(t) at the design ride height,
  P - P_static(m_s(t)) (:meth:`~plant_emulator.physical.PhysicalQuarterCar.
  bellow_pressure_deviation_pa`). That is also what the recorded row's ``bellow_pressure_pa``
  column holds, so the paper plant's and the physical plant's rows mean the same thing.
* **Initial state.** A scenario's ``initial_state`` is given in those design coordinates
  (z_s, z_s', z_u, z_u', P_as): the corner starts with the heights and velocities given and with
  air at the ambient temperature at the absolute pressure P_static(m_s(0)) + P_as in the bellow
  at its height z_as0 + z_s - z_u, the spool centred. All zero is the rest state
  :meth:`~plant_emulator.physical.PhysicalQuarterCar.static_state` of the reference load.
* **Extra columns.** The gauge pressure P - P_atm and the three states that are not in the
  design state (air mass, spool position, polytropic constant), so a recorded run holds the
  whole state (the bound's warm start and replay need it).
* **Sensors.** :meth:`sensor_reading` is the true :meth:`sensor_values` (heights, GAUGE
  pressure) through :class:`~plant_emulator.physical_sensors.SensorModel` (lag and noise),
  stepped once per sample time: asking again at the same time (the emulator's pre-roll repeats
  the t = 0 frame) returns the same reading, so the emulator and the offline sensor path read
  the same numbers. Without sensor parameters the readings are the true values.
* **Compiled period.** :meth:`PhysicalCorner.period_function` is the stepper's fast path, as the
  paper plant's: the ODE, RK4 and the row traced once into straight-line Python
  (:mod:`plant_emulator.codegen`), bit for bit the generic path, about 3x cheaper a period.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from plant_emulator.codegen import TRACING_OPS, compile_period
from plant_emulator.physical import PhysicalQuarterCar
from plant_emulator.physical_parameters import PhysicalParameters, SensorParameters
from plant_emulator.physical_sensors import SensorModel
from plant_emulator.profiles import MassProfile
from plant_emulator.road import RoadProfile

PHYSICAL_EXTRA_COLUMNS: tuple[str, ...] = (
    "bellow_gauge_pressure_pa",
    "air_mass_kg",
    "spool_position",
    "air_polytropic_constant",
)
"""Columns the physical corner records besides :data:`plant_emulator.stepper.PLANT_COLUMNS`
(Pa, kg, -, Pa (m^3/kg)^n)."""


class PhysicalCorner(PhysicalQuarterCar):
    """The physical plant of ``parameters`` with sensors (``None``: exact readings).

    ``sample_period_s`` is the sensor model's sample period in s (the control period); without
    it the time since the previous reading is used.
    """

    model: str = "physical"
    runaway_limits: tuple[float, ...] = (1.0, 50.0, 1.0, 50.0, 1.0, 10.0, 1e12)
    """A state beyond these magnitudes counts as divergence: heights 1 m, velocities 50 m/s
    (as the paper plant's), air mass 1 kg (the bellow holds about 0.01 kg at 7 bar), spool
    position 10 (the lag keeps it within +-1), polytropic constant 1e12 Pa (m^3/kg)^n (about
    1e5 at rest)."""
    extra_columns: tuple[str, ...] = PHYSICAL_EXTRA_COLUMNS
    design_state_is_state: bool = False
    """The design state's pressure is a deviation from the true load's static pressure."""

    def __init__(
        self,
        parameters: PhysicalParameters,
        road: RoadProfile,
        mass: MassProfile,
        sensors: SensorParameters | None = None,
        sample_period_s: float | None = None,
    ) -> None:
        super().__init__(parameters, road, mass)
        self.sensors = sensors
        self.sample_period_s = sample_period_s
        self.sensor_model = SensorModel(sensors) if sensors is not None else None
        self._reading_t_s: float | None = None
        self._reading: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def initial_state(self, design_state: Sequence[float]) -> tuple[float, ...]:
        """The seven-state start for the design-model start ``design_state`` (see the module
        docstring); raises ValueError when the pressure it asks for is not above vacuum."""
        z_s, v_s, z_u, v_u, deviation_pa = (float(value) for value in design_state)
        p = self.parameters
        pressure_pa = self.static_pressure_pa(self.reference_mass_kg) + deviation_pa
        if not pressure_pa > 0.0:
            raise ValueError(
                f"an initial bellow pressure deviation of {deviation_pa:g} Pa asks for "
                f"{pressure_pa:g} Pa absolute: it must stay above vacuum (above "
                f"{-self.static_pressure_pa(self.reference_mass_kg):g} Pa at this load)"
            )
        height_m = max(p.bellow_initial_height_m + z_s - z_u, p.minimum_bellow_height_m)
        air_mass_kg, constant = self.air_at(pressure_pa, height_m)
        return (z_s, v_s, z_u, v_u, air_mass_kg, 0.0, constant)

    def design_state(
        self, t_s: float, state: Sequence[float]
    ) -> tuple[float, float, float, float, float]:
        """(z_s m, z_s' m/s, z_u m, z_u' m/s, P - P_static(m_s(t)) Pa) with the true load."""
        return (state[0], state[1], state[2], state[3],
                self.bellow_pressure_deviation_pa(t_s, state))

    def extra_values(self, t_s: float, state: Sequence[float]) -> tuple[float, ...]:
        """(gauge pressure Pa, air mass kg, spool position, polytropic constant)."""
        gauge_pa = self.pressure_pa(state) - self.parameters.atmospheric_pressure_pa
        return (gauge_pa, state[4], state[5], state[6])

    def sensor_reading(self, t_s: float, state: Sequence[float]) -> tuple[float, float, float]:
        """(body height m, wheel height m, gauge pressure Pa) as the sensors read them at
        ``t_s``: lagged and noisy, one sample per distinct time (see the module docstring)."""
        if self.sensor_model is None:
            return self.sensor_values(t_s, state)
        if self._reading_t_s is not None and t_s == self._reading_t_s:
            return self._reading
        if self.sample_period_s is not None:
            period_s = self.sample_period_s
        else:
            period_s = 0.0 if self._reading_t_s is None else t_s - self._reading_t_s
        self._reading = self.sensor_model.sample(self.sensor_values(t_s, state), period_s)
        self._reading_t_s = t_s
        return self._reading

    # -- the compiled period (the stepper's fast path) ----------------------------------------

    def period_function(self, period_s: float, substeps: int) -> Callable[..., tuple[float, ...]]:
        """``f(t_s, x0, .., x6, u)`` -> (the state after ``rk4_hold`` over ``period_s`` in
        ``substeps`` substeps, then row k at ``t_s`` without its time and voltage: the design
        state, road height, mass, body acceleration, RSD and RTF, then the extra columns):
        :meth:`derivative`, ``rk4_hold``, :meth:`design_state`, :meth:`outputs` and
        :meth:`extra_values` traced once into one function (:mod:`plant_emulator.codegen`, as
        the paper plant's :meth:`~plant_emulator.model.QuarterCar.period_function`),
        bit-for-bit equal to calling them. The sensors are not in it (:meth:`sensor_reading`)."""
        p = self.parameters

        def rhs(t: Any, x: Sequence[Any], u: Any, road_m: Any, road_velocity_m_s: Any,
                mass_kg: Any) -> tuple[Any, ...]:
            return self.rhs(TRACING_OPS, x, u, road_m, road_velocity_m_s, mass_kg)

        def row(state: Sequence[Any], road_m: Any, road_velocity_m_s: Any,
                mass_kg: Any) -> tuple[Any, ...]:
            derived = self.derived(TRACING_OPS, state, road_m, road_velocity_m_s, mass_kg)
            pressure_pa = self._air(TRACING_OPS, state)[0]  # what pressure_pa() computes
            return (
                # design_state(): the heights, velocities and P - P_static(m_s(t))
                state[0], state[1], state[2], state[3],
                pressure_pa - self.static_pressure_pa(mass_kg),
                # outputs(): road height, mass, body acceleration, RSD, RTF
                road_m, mass_kg, derived[0], derived[5], derived[6],
                # extra_values(): gauge pressure, air mass, spool position, polytropic constant
                pressure_pa - p.atmospheric_pressure_pa, state[4], state[5], state[6],
            )

        return compile_period(self, "physical_period", period_s, substeps, rhs, row)
