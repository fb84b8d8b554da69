"""Parameters of the physical quarter-car plant (:mod:`plant_emulator.physical`), all SI.

Why these defaults (the computation is repeated in the tests):

* Masses, damper, tire, rattle space, z_as0, R, T and the bellow area A = 0.0047 m^2 are the
  paper's Table 2. Table 2's mechanical spring k_s = 16000 N/m is kept as a real coil spring in
  parallel with the bellow (an air-assisted corner). The paper's model works in deviations from
  rest, so it never needed the spring's preload; a plant under gravity does. With A = 0.0047 m^2
  alone, A (P - P_atm) = 550 kg g needs 11.5 bar gauge, above the 8 bar absolute supply, so the
  coil spring carries ``spring_force_at_ride_height_n`` = 4000 N at the design ride height and
  the bellow the rest: 2.97 bar gauge (3.98 bar abs) at 550 kg, 5.05 bar gauge at the paper's
  650 kg peak and 6.09 bar gauge at 700 kg, all below the 7 bar gauge supply, so the valve can
  level every load of the paper's profile (at 700 kg the fill flow is down to 54 % of choked).
  Keeping A and the bellow volume A z_as0 keeps the controllers' valve authority
  (gamma R T / V A q, about 9.8 kN/s at 0.015 kg/s) as in CONTROL_NOTES.md. The spring then has
  a preload compression of 0.25 m (plausible for a coil spring of about 0.4 m free length) and
  stays in compression over the whole travel.
* Small-signal stiffness at 550 kg: bellow gamma P A^2 / V = 1.4 * 3.98e5 * 0.0047 / 0.18 =
  14.5 kN/m, plus 16 kN/m spring = 30.5 kN/m: body mode near 1.2 Hz, a typical passenger-car
  value (the paper plant at rest has only k_s + k_a = 19 kN/m, 0.93 Hz). No auxiliary reservoir
  is needed for a plausible stiffness, so ``reservoir_volume_m3`` defaults to 0 (it would also
  cut the valve's authority per kg of air); a positive value adds a volume connected without
  restriction (no orifice between bellow and tank: no frequency-dependent stiffness).
* Valve: C = 1.65e-8 m^3/(s Pa) (1.65 dm^3/(s bar)), b = 0.3. Fully open into the static bellow
  at 550 kg: r = 3.98/8 = 0.497, phi = sqrt(1 - ((0.497 - 0.3)/0.7)^2) = 0.959, so
  q = C rho0 p_supply phi = 1.65e-8 * 1.185 * 8e5 * 0.959 = 0.0150 kg/s, the paper's 0.015 kg/s
  (760 l/min ANR delivered). Its ISO nominal flow (6 bar gauge in, 1 bar drop) is about
  420 l/min. Exhausting the same bellow (choked, r = 0.25 < b) gives 0.0078 kg/s: a real valve
  empties a low-pressure bellow more slowly than it fills it. Dead band +-0.2 V of a 10 V range,
  spool lag 5 ms (a fast proportional spool valve).
* Air: n = 1.4 (the paper's gamma) for ride-frequency motion, with a 3 s thermal time constant
  (the order of a 1 L bellow's wall heat exchange) that returns the air to T at rest, so every
  rest state is ideal gas at T.
* Bump stops: 40 mm free travel (= z_R) each way, then F = k e + k3 e^3 with k = 50 kN/m and
  k3 = 2e9 N/m^3 (polyurethane jounce bumper: 2.5 kN at 10 mm, 17 kN at 20 mm).
* Sensors: 100 Hz first-order height sensors with 0.1 mm noise; 200 Hz pressure sensor with
  500 Pa noise (0.05 % of a 10 bar span).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from itertools import pairwise
from typing import Any

from pneusus_hil.config import number, replace_numbers
from pneusus_hil.errors import ConfigError

STANDARD_GRAVITY_M_S2 = 9.80665

_AREA_TABLE_KEYS = ("bellow_area_table_height_m", "bellow_area_table_area_m2")


@dataclass(frozen=True)
class PhysicalParameters:
    """A quarter car under gravity with an air bellow in absolute pressure and a 5/3 valve.

    Attributes:
        unsprung_mass_kg: m_u (Table 2).
        suspension_stiffness_n_m: k_s of the coil spring in parallel with the bellow (Table 2).
        spring_force_at_ride_height_n: coil-spring force at the design ride height (z_s = z_u).
        suspension_damping_n_s_m: c_a (Table 2).
        tire_stiffness_n_m: k_t (Table 2).
        tire_damping_n_s_m: c_t (Table 2).
        rattle_space_m: z_R, the deflection that makes RSD = 1 (Table 2).
        compression_stop_gap_m: free deflection from ride height before the jounce bumper.
        rebound_stop_gap_m: free extension from ride height before the rebound stop.
        bump_stop_stiffness_n_m: k of both stops, F = k e + k3 e^3 for penetration e.
        bump_stop_cubic_stiffness_n_m3: k3 of both stops (the progression).
        bellow_initial_height_m: z_as0, bellow height at the design ride height (Table 2).
        bellow_area_m2: effective area A (Table 2), used when no area table is given.
        bellow_area_table_height_m: optional bellow heights (strictly increasing) of an area
            table; the effective area is interpolated linearly and held constant outside.
        bellow_area_table_area_m2: effective areas at those heights.
        reservoir_volume_m3: auxiliary volume connected to the bellow without restriction.
        minimum_bellow_height_m: numerical floor of the bellow height (never reached with stops).
        gas_constant_j_kg_k: R of air (Table 2).
        polytropic_index: n of P / rho^n = const faster than the thermal time constant,
            1.0 (isothermal) to 1.4 (adiabatic).
        thermal_time_constant_s: time constant of the heat exchange that brings the air back
            to ``air_temperature_k`` at rest.
        air_temperature_k: T of the supply and of the bellow air at the reference rest state.
        atmospheric_pressure_pa: exhaust pressure, absolute.
        supply_pressure_pa: supply (tank or compressor line) pressure, absolute.
        valve_sonic_conductance_m3_s_pa: ISO 6358 C of each fully open path.
        valve_critical_pressure_ratio: ISO 6358 b.
        valve_laminar_pressure_ratio: start of the laminar branch near r = 1.
        valve_time_constant_s: first-order lag of the spool position behind the command.
        valve_dead_band_v: spool overlap expressed in command volts (each side of 0).
        valve_voltage_limit_v: command giving full spool travel; commands are clamped to it.
        gravity_m_s2: g.
    """

    unsprung_mass_kg: float = 60.0
    suspension_stiffness_n_m: float = 16000.0
    spring_force_at_ride_height_n: float = 4000.0
    suspension_damping_n_s_m: float = 2300.0
    tire_stiffness_n_m: float = 145000.0
    tire_damping_n_s_m: float = 1100.0
    rattle_space_m: float = 0.04
    compression_stop_gap_m: float = 0.04
    rebound_stop_gap_m: float = 0.04
    bump_stop_stiffness_n_m: float = 50_000.0
    bump_stop_cubic_stiffness_n_m3: float = 2e9
    bellow_initial_height_m: float = 0.18
    bellow_area_m2: float = 0.0047
    bellow_area_table_height_m: tuple[float, ...] = ()
    bellow_area_table_area_m2: tuple[float, ...] = ()
    reservoir_volume_m3: float = 0.0
    minimum_bellow_height_m: float = 0.01
    gas_constant_j_kg_k: float = 287.5
    polytropic_index: float = 1.4
    thermal_time_constant_s: float = 3.0
    air_temperature_k: float = 293.15
    atmospheric_pressure_pa: float = 101_325.0
    supply_pressure_pa: float = 8e5
    valve_sonic_conductance_m3_s_pa: float = 1.65e-8
    valve_critical_pressure_ratio: float = 0.3
    valve_laminar_pressure_ratio: float = 0.999
    valve_time_constant_s: float = 0.005
    valve_dead_band_v: float = 0.2
    valve_voltage_limit_v: float = 10.0
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2

    def __post_init__(self) -> None:
        heights = tuple(float(h) for h in self.bellow_area_table_height_m)
        areas = tuple(float(a) for a in self.bellow_area_table_area_m2)
        object.__setattr__(self, "bellow_area_table_height_m", heights)
        object.__setattr__(self, "bellow_area_table_area_m2", areas)
        if len(heights) != len(areas):
            raise ValueError(
                f"the bellow area table has {len(heights)} heights but {len(areas)} areas"
            )
        if heights and len(heights) < 2:
            raise ValueError("a bellow area table needs at least two points")
        if any(b <= a for a, b in pairwise(heights)):
            raise ValueError(f"the bellow area table heights must increase, not {heights}")
        if any(not (1e-5 <= a <= 1.0) for a in areas):
            raise ValueError(f"every bellow area must be in [1e-5, 1] m^2, not {areas}")

    def inconsistencies(self) -> list[tuple[str, str]]:
        """(field, what is required) of every violated cross-field rule; empty when consistent.

        Checked by :meth:`from_table` (as a ConfigError) and by the plant's constructor.
        """
        rules = (
            (
                "supply_pressure_pa",
                self.supply_pressure_pa > self.atmospheric_pressure_pa,
                f"must be above atmospheric_pressure_pa = {self.atmospheric_pressure_pa:g}",
            ),
            (
                "valve_dead_band_v",
                self.valve_dead_band_v < self.valve_voltage_limit_v,
                f"must be below valve_voltage_limit_v = {self.valve_voltage_limit_v:g}",
            ),
            (
                "valve_critical_pressure_ratio",
                self.valve_critical_pressure_ratio < self.valve_laminar_pressure_ratio,
                "must be below valve_laminar_pressure_ratio = "
                f"{self.valve_laminar_pressure_ratio:g}",
            ),
        )
        return [(field, required) for field, ok, required in rules if not ok]

    @property
    def has_area_table(self) -> bool:
        """True when the effective area follows the height table."""
        return bool(self.bellow_area_table_height_m)

    @classmethod
    def from_table(
        cls, values: Mapping[str, Any], prefix: str = "plant.", source: str | None = None
    ) -> PhysicalParameters:
        """Build from a TOML table; unknown fields and out-of-range values are rejected.

        The area table is given as two arrays of numbers of equal length; giving it together
        with ``bellow_area_m2`` is rejected as ambiguous.
        """
        positive = (1e-12, None)
        bounds = {
            "unsprung_mass_kg": (1.0, 1000.0),
            "suspension_stiffness_n_m": (0.0, None),
            "spring_force_at_ride_height_n": (0.0, None),
            "suspension_damping_n_s_m": (0.0, None),
            "tire_stiffness_n_m": positive,
            "tire_damping_n_s_m": (0.0, None),
            "rattle_space_m": positive,
            "compression_stop_gap_m": (0.0, 1.0),
            "rebound_stop_gap_m": (0.0, 1.0),
            "bump_stop_stiffness_n_m": (0.0, 1e8),
            "bump_stop_cubic_stiffness_n_m3": (0.0, 1e14),
            "bellow_initial_height_m": (0.01, 2.0),
            "bellow_area_m2": (1e-5, 1.0),
            "reservoir_volume_m3": (0.0, 1.0),
            "minimum_bellow_height_m": (1e-4, 1.0),
            "gas_constant_j_kg_k": positive,
            "polytropic_index": (1.0, 1.4),
            "thermal_time_constant_s": (0.01, 1e6),
            "air_temperature_k": (150.0, 500.0),
            "atmospheric_pressure_pa": (1e4, 2e5),
            "supply_pressure_pa": (1e4, 5e6),
            "valve_sonic_conductance_m3_s_pa": (0.0, 1e-5),
            "valve_critical_pressure_ratio": (0.0, 0.99),
            "valve_laminar_pressure_ratio": (0.9, 0.99999),
            "valve_time_constant_s": (1e-5, 1.0),
            "valve_dead_band_v": (0.0, 100.0),
            "valve_voltage_limit_v": (0.1, 100.0),
            "gravity_m_s2": (0.0, 100.0),
        }
        scalars = {key: value for key, value in values.items() if key not in _AREA_TABLE_KEYS}
        result = replace_numbers(cls(), scalars, prefix, source, bounds)
        table = {key: values[key] for key in _AREA_TABLE_KEYS if key in values}
        if table:
            result = _with_area_table(result, values, table, prefix, source)
        for key, required in result.inconsistencies():
            raise ConfigError(f"{prefix}{key}", getattr(result, key), required, source)
        return result


def _with_area_table(
    result: PhysicalParameters,
    values: Mapping[str, Any],
    table: Mapping[str, Any],
    prefix: str,
    source: str | None,
) -> PhysicalParameters:
    if len(table) != 2:
        missing = next(key for key in _AREA_TABLE_KEYS if key not in table)
        raise ConfigError(f"{prefix}{missing}", None, "the area table needs both arrays", source)
    if "bellow_area_m2" in values:
        raise ConfigError(
            f"{prefix}bellow_area_m2", values["bellow_area_m2"],
            "give either bellow_area_m2 or the area table, not both", source,
        )
    columns: dict[str, tuple[float, ...]] = {}
    for key, low, high in (
        ("bellow_area_table_height_m", 0.0, 2.0),
        ("bellow_area_table_area_m2", 1e-5, 1.0),
    ):
        raw = table[key]
        if not isinstance(raw, list | tuple) or len(raw) < 2:
            raise ConfigError(f"{prefix}{key}", raw, "must be an array of at least 2 numbers",
                              source)
        columns[key] = tuple(
            number(item, f"{prefix}{key}[{index}]", low=low, high=high, source=source)
            for index, item in enumerate(raw)
        )
    heights = columns["bellow_area_table_height_m"]
    areas = columns["bellow_area_table_area_m2"]
    if len(heights) != len(areas):
        raise ConfigError(f"{prefix}bellow_area_table_area_m2", list(areas),
                          f"must have as many entries as the {len(heights)} heights", source)
    if any(b <= a for a, b in pairwise(heights)):
        raise ConfigError(f"{prefix}bellow_area_table_height_m", list(heights),
                          "must be strictly increasing", source)
    return replace(result, bellow_area_table_height_m=heights, bellow_area_table_area_m2=areas)


@dataclass(frozen=True)
class SensorParameters:
    """First-order lag and white Gaussian noise of the three corner sensors.

    Attributes:
        height_bandwidth_hz: -3 dB bandwidth of both height sensors (time constant 1/(2 pi f)).
        height_noise_std_m: standard deviation of the white noise on each height, m.
        pressure_bandwidth_hz: -3 dB bandwidth of the bellow pressure sensor.
        pressure_noise_std_pa: standard deviation of the white noise on the pressure, Pa.
        seed: seed of the noise generator (``random.Random``); equal seeds, equal noise.
    """

    height_bandwidth_hz: float = 100.0
    height_noise_std_m: float = 1e-4
    pressure_bandwidth_hz: float = 200.0
    pressure_noise_std_pa: float = 500.0
    seed: int = 1

    @classmethod
    def from_table(
        cls, values: Mapping[str, Any], prefix: str = "plant.sensors.", source: str | None = None
    ) -> SensorParameters:
        """Build from a TOML table; unknown fields and out-of-range values are rejected."""
        bounds = {
            "height_bandwidth_hz": (0.01, 1e5),
            "height_noise_std_m": (0.0, 0.1),
            "pressure_bandwidth_hz": (0.01, 1e5),
            "pressure_noise_std_pa": (0.0, 1e6),
            "seed": (0, 2**63 - 1),
        }
        return replace_numbers(cls(), values, prefix, source, bounds)
