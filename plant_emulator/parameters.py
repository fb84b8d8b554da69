"""Physical parameters of the pneumatic quarter car (paper Table 2 and CONTROL_NOTES defaults).

All values are SI. The values the paper leaves open (valve flow gain, pneumatic stiffness k_a,
modelling error p(t)) take the defaults established in ``CONTROL_NOTES.md``; they are part of the
plant and unknown to the controllers.
"""

from __future__ import annotations

from dataclasses import dataclass

from pneusus_hil.config import replace_numbers

STANDARD_GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class PlantParameters:
    """Quarter car with an air bellow driven by a proportional valve (paper eqs. 1-11).

    Attributes:
        unsprung_mass_kg: m_u, wheel and axle.
        suspension_stiffness_n_m: k_s, mechanical spring.
        suspension_damping_n_s_m: c_a, damper.
        tire_stiffness_n_m: k_t.
        tire_damping_n_s_m: c_t.
        rattle_space_m: z_R, the deflection that makes RSD = 1.
        bellow_initial_height_m: z_as0, bellow height at zero deflection.
        bellow_area_m2: A_as, working area of the bellow.
        gas_constant_j_kg_k: R of air.
        polytropic_index: gamma.
        air_temperature_k: T.
        valve_flow_gain_kg_s_v: sigma_sv * q_as, mass flow per volt of valve command.
        pneumatic_stiffness_n_m: k_a, the bellow's own stiffness, a disturbance d(t) (eq. 10).
        modelling_error_amplitude_m_s3: amplitude of p(t) in the x5 equation (eq. 11).
        modelling_error_frequency_rad_s: angular frequency of p(t) = a sin(w t).
        gravity_m_s2: g in the tire lift-off rule (eq. 2) and RTF (eq. 16).
        minimum_bellow_height_m: numerical floor of the bellow height in the volume term.
    """

    unsprung_mass_kg: float = 60.0
    suspension_stiffness_n_m: float = 16000.0
    suspension_damping_n_s_m: float = 2300.0
    tire_stiffness_n_m: float = 145000.0
    tire_damping_n_s_m: float = 1100.0
    rattle_space_m: float = 0.04
    bellow_initial_height_m: float = 0.18
    bellow_area_m2: float = 0.0047
    gas_constant_j_kg_k: float = 287.5
    polytropic_index: float = 1.4
    air_temperature_k: float = 293.15
    valve_flow_gain_kg_s_v: float = 0.0015
    pneumatic_stiffness_n_m: float = 3000.0
    modelling_error_amplitude_m_s3: float = 0.2
    modelling_error_frequency_rad_s: float = 3.0
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    minimum_bellow_height_m: float = 0.01

    @classmethod
    def from_table(
        cls, values: dict, prefix: str = "plant.", source: str | None = None
    ) -> PlantParameters:
        """Build from a TOML table; unknown fields and out-of-range values are rejected."""
        positive = (1e-12, None)
        bounds = {
            "unsprung_mass_kg": (1.0, 1000.0),
            "suspension_stiffness_n_m": positive,
            "suspension_damping_n_s_m": (0.0, None),
            "tire_stiffness_n_m": positive,
            "tire_damping_n_s_m": (0.0, None),
            "rattle_space_m": positive,
            "bellow_initial_height_m": (0.01, 2.0),
            "bellow_area_m2": (1e-5, 1.0),
            "gas_constant_j_kg_k": positive,
            "polytropic_index": (1.0, 1.67),
            "air_temperature_k": (150.0, 500.0),
            "valve_flow_gain_kg_s_v": (0.0, 1.0),
            "pneumatic_stiffness_n_m": (0.0, None),
            "modelling_error_amplitude_m_s3": (0.0, 100.0),
            "modelling_error_frequency_rad_s": (0.0, 1e4),
            "gravity_m_s2": (0.0, 100.0),
            "minimum_bellow_height_m": (1e-4, 1.0),
        }
        return replace_numbers(cls(), values, prefix, source, bounds)
