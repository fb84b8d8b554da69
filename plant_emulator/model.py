"""The pneumatic quarter-car model of the paper, eqs. (1)-(11), as a pure function.

State vector (SI), in this order::

    0 body_height_m        z_s = x1
    1 body_velocity_m_s    z_s' = x2
    2 wheel_height_m       z_u = x3
    3 wheel_velocity_m_s   z_u' = x4
    4 bellow_pressure_pa   P_as (gauge deviation from the static pressure, as in the paper)

The bellow pressure is integrated (eq. 8, plus the modelling error p(t) of eq. 11 mapped to the
pressure); the controller's x5 = A_as P_as / m_s(t) is derived from it, never integrated. The
pneumatic stiffness k_a acts on both masses as the disturbance d(t) of eq. (10).

Tire lift-off (a departure from eq. 2): the states are deviations from the static equilibrium,
so the tire force F_t = k_t (z_u - z_r) + c_t (z_u' - z_r') is the *dynamic* force, and the
contact force is (m_s + m_u) g - F_t. A tire can only push: when F_t reaches the static load,
the wheel leaves the road and F_t stays at the static load (zero contact force; the wheel feels
its weight and falls back). Eq. (2) sets F_t to 0 instead, which in these deviation coordinates
removes the load at lift-off and pushes the wheel up: after any lift-off the quarter car would
float away (measured: every controller and passive "diverge" on an 8 cm x 2 m bump at 20 m/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_emulator.parameters import PlantParameters
from plant_emulator.profiles import MassProfile
from plant_emulator.road import RoadProfile

State = tuple[float, float, float, float, float]

STATE_NAMES: tuple[str, ...] = (
    "body_height_m",
    "body_velocity_m_s",
    "wheel_height_m",
    "wheel_velocity_m_s",
    "bellow_pressure_pa",
)


@dataclass(frozen=True)
class PlantOutputs:
    """Derived quantities of one state, all SI.

    ``x5_m_s2`` is A_as P_as / m_s(t); ``relative_suspension_deflection`` is (z_s - z_u)/z_R
    (eq. 15) and ``relative_tire_force`` is F_t / ((m_s + m_u) g) (eq. 16).
    """

    sprung_mass_kg: float
    road_height_m: float
    body_acceleration_m_s2: float
    wheel_acceleration_m_s2: float
    tire_force_n: float
    bellow_force_n: float
    x5_m_s2: float
    relative_suspension_deflection: float
    relative_tire_force: float
    wheel_lifted: bool


class QuarterCar:
    """The plant: parameters plus road and load profiles; ``derivative`` is pure in (t, x, u)."""

    def __init__(self, parameters: PlantParameters, road: RoadProfile, mass: MassProfile) -> None:
        self.parameters = parameters
        self.road = road
        self.mass = mass
        p = parameters
        self._gamma_r_t = p.polytropic_index * p.gas_constant_j_kg_k * p.air_temperature_k
        self._inv_r_t = 1.0 / (p.gas_constant_j_kg_k * p.air_temperature_k)

    def _forces(self, t_s: float, state: State, mass_kg: float) -> tuple[float, float, float]:
        """Return (suspension force on the body, tire force on the wheel, bellow force) in N."""
        p = self.parameters
        z_s, v_s, z_u, v_u, pressure_pa = state
        deflection_m = z_s - z_u
        deflection_rate_m_s = v_s - v_u
        suspension_n = (
            p.suspension_stiffness_n_m + p.pneumatic_stiffness_n_m
        ) * deflection_m + p.suspension_damping_n_s_m * deflection_rate_m_s
        tire_n = p.tire_stiffness_n_m * (z_u - self.road.height_m(t_s)) + p.tire_damping_n_s_m * (
            v_u - self.road.velocity_m_s(t_s)
        )
        static_load_n = (mass_kg + p.unsprung_mass_kg) * p.gravity_m_s2
        if tire_n > static_load_n:
            tire_n = static_load_n  # lifted: no contact force, the wheel carries its weight
        return suspension_n, tire_n, p.bellow_area_m2 * pressure_pa

    def derivative(self, t_s: float, state: State, valve_voltage_v: float) -> State:
        """Time derivative of ``state`` at ``t_s`` under the valve command ``valve_voltage_v``."""
        p = self.parameters
        z_s, v_s, z_u, v_u, pressure_pa = state
        mass_kg = self.mass.mass_kg(t_s)
        suspension_n, tire_n, bellow_n = self._forces(t_s, state, mass_kg)
        body_acceleration = (bellow_n - suspension_n) / mass_kg
        wheel_acceleration = (suspension_n - bellow_n - tire_n) / p.unsprung_mass_kg
        height_m = max(p.bellow_initial_height_m + z_s - z_u, p.minimum_bellow_height_m)
        mass_flow_kg_s = p.valve_flow_gain_kg_s_v * valve_voltage_v
        pressure_rate = (
            self._gamma_r_t
            / (p.bellow_area_m2 * height_m)
            * (mass_flow_kg_s - pressure_pa * p.bellow_area_m2 * (v_s - v_u) * self._inv_r_t)
        )
        modelling_error_m_s3 = p.modelling_error_amplitude_m_s3 * math.sin(
            p.modelling_error_frequency_rad_s * t_s
        )
        pressure_rate += mass_kg * modelling_error_m_s3 / p.bellow_area_m2
        return (v_s, body_acceleration, v_u, wheel_acceleration, pressure_rate)

    def outputs(self, t_s: float, state: State) -> PlantOutputs:
        """Derived quantities (accelerations, tire force, RSD, RTF, x5) of ``state`` at ``t_s``."""
        p = self.parameters
        mass_kg = self.mass.mass_kg(t_s)
        suspension_n, tire_n, bellow_n = self._forces(t_s, state, mass_kg)
        static_load_n = (mass_kg + p.unsprung_mass_kg) * p.gravity_m_s2
        tire_raw = p.tire_stiffness_n_m * (state[2] - self.road.height_m(t_s))
        tire_raw += p.tire_damping_n_s_m * (state[3] - self.road.velocity_m_s(t_s))
        return PlantOutputs(
            sprung_mass_kg=mass_kg,
            road_height_m=self.road.height_m(t_s),
            body_acceleration_m_s2=(bellow_n - suspension_n) / mass_kg,
            wheel_acceleration_m_s2=(suspension_n - bellow_n - tire_n) / p.unsprung_mass_kg,
            tire_force_n=tire_n,
            bellow_force_n=bellow_n,
            x5_m_s2=bellow_n / mass_kg,
            relative_suspension_deflection=(state[0] - state[2]) / p.rattle_space_m,
            relative_tire_force=tire_n / static_load_n,
            wheel_lifted=tire_raw >= static_load_n,
        )
