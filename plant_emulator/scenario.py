"""The plant side of a scenario: plant, road, load profile, initial state, duration, faults.

:class:`PlantScenario` is everything the plant emulator needs; the offline scenario of
:mod:`pneusus_hil.sim.scenario` extends it with the controller parameters. The TOML tables that
describe the plant side (``[plant]``, ``[road]``, ``[mass]``, ``[initial_state]``,
``[[faults]]``) are read here by :func:`plant_fields_from_toml`, with every field validated so
an error names the file, the field, the value and the allowed range.

``[plant] model`` chooses the plant (:data:`PLANT_MODELS`, default: the base scenario's, which
is ``paper`` for every built-in one): ``paper`` reads the other ``[plant]`` fields as
:class:`~plant_emulator.parameters.PlantParameters`, ``physical`` as
:class:`~plant_emulator.physical_parameters.PhysicalParameters` plus an optional
``[plant.sensors]`` table (:class:`~plant_emulator.physical_parameters.SensorParameters`: lag
and noise of the corner's sensors; the physical corner always has them, with those defaults
unless changed). Either way the fields are changes to the model's defaults.
``[initial_state]`` is in the controllers' design coordinates for both plants: heights and
velocities, and ``bellow_pressure_pa`` as the deviation from the static pressure of the load at
t = 0 (the paper plant integrates exactly that; the physical corner starts with the air that
gives it, :meth:`plant_emulator.physical_corner.PhysicalCorner.initial_state`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from plant_emulator.faults import FaultSpec, faults_from_toml
from plant_emulator.model import State
from plant_emulator.ops import SCALAR_OPS
from plant_emulator.parameters import PlantParameters
from plant_emulator.physical import Bellow
from plant_emulator.physical_parameters import PhysicalParameters, SensorParameters
from plant_emulator.profiles import ConstantMass, MassProfile, SineMass, StepMass
from plant_emulator.road import (
    BumpRoad,
    FlatRoad,
    Iso8608Road,
    RoadProfile,
    SineRoad,
    StepRoad,
)
from pneusus_hil.config import choice, integer, number, reject_unknown_keys, table
from pneusus_hil.errors import ConfigError

#: Scenario TOML tables that describe the plant side.
PLANT_TABLES: tuple[str, ...] = ("plant", "road", "mass", "initial_state", "faults")

#: The plants a scenario can choose with ``[plant] model``.
PLANT_MODELS: tuple[str, ...] = ("paper", "physical")

#: Initial-state fields of a scenario TOML with their allowed ranges (SI).
INITIAL_STATE_LIMITS: dict[str, tuple[float, float]] = {
    "body_height_m": (-0.2, 0.2),
    "body_velocity_m_s": (-5.0, 5.0),
    "wheel_height_m": (-0.2, 0.2),
    "wheel_velocity_m_s": (-5.0, 5.0),
    "bellow_pressure_pa": (-5e5, 1e6),
}


@dataclass(frozen=True)
class PlantScenario:
    """Everything the plant needs for one run.

    Attributes:
        name: short identifier used in file names and tables.
        plant: parameters of the plant; their type chooses it (:attr:`plant_model`):
            :class:`PlantParameters` the paper plant, :class:`PhysicalParameters` the physical
            corner.
        road: road profile z_r(t).
        mass: sprung-mass profile m_s(t).
        initial_state: (z_s m, z_s' m/s, z_u m, z_u' m/s, P_as Pa) at t = 0, in the
            controllers' design coordinates (P_as: deviation from the static pressure).
        duration_s: simulated time in s.
        maximum_plant_step_s: longest RK4 substep of the plant integration in s.
        faults: the fault schedule of the plant emulator (``[[faults]]``, see
            :mod:`plant_emulator.faults`); the offline loop ignores it.
        sensors: lag and noise of the physical corner's sensors (``None``: exact readings;
            the paper plant's are always exact).
    """

    name: str
    plant: PlantParameters | PhysicalParameters = field(default_factory=PlantParameters)
    road: RoadProfile = field(default_factory=SineRoad)
    mass: MassProfile = field(default_factory=SineMass)
    initial_state: State = (0.05, 0.0, 0.0, 0.0, 0.5e5)
    duration_s: float = 10.0
    maximum_plant_step_s: float = 1e-3
    faults: tuple[FaultSpec, ...] = ()
    sensors: SensorParameters | None = None

    @property
    def plant_model(self) -> str:
        """``paper`` or ``physical`` (:data:`PLANT_MODELS`)."""
        return plant_model_of(self.plant)


def plant_model_of(parameters: PlantParameters | PhysicalParameters) -> str:
    """The ``plant.model`` name of a plant's parameters."""
    return "physical" if isinstance(parameters, PhysicalParameters) else "paper"


def plant_fields_from_toml(
    values: Mapping[str, Any], base: PlantScenario, duration_s: float, source: str | None
) -> dict[str, Any]:
    """The plant-side fields of a scenario TOML, as changes to ``base``.

    Only the tables present in ``values`` are returned; ``duration_s`` (already validated) sets
    the length of a generated random road.
    """
    changes: dict[str, Any] = {}
    if "plant" in values:
        changes.update(_plant_from_table(values["plant"], base, source))
    if "road" in values:
        changes["road"] = _road_from_table(values["road"], source, duration_s)
    if "mass" in values:
        changes["mass"] = _mass_from_table(values["mass"], source)
    if "initial_state" in values:
        changes["initial_state"] = _initial_state(values["initial_state"], base.initial_state,
                                                  source)
    if "faults" in values:
        changes["faults"] = faults_from_toml(values["faults"], source)
    plant = changes.get("plant", base.plant)
    if isinstance(plant, PhysicalParameters):
        check_physical_start(plant, changes.get("mass", base.mass),
                             changes.get("initial_state", base.initial_state), source)
    return changes


def _plant_from_table(values: Any, base: PlantScenario, source: str | None) -> dict[str, Any]:
    """``plant`` (and ``sensors``) of a ``[plant]`` table: its ``model`` chooses the plant."""
    values = dict(table(values, "plant", source))
    model = choice(values.pop("model", base.plant_model), "plant.model", PLANT_MODELS, source)
    sensors = values.pop("sensors", None)
    if model == "paper":
        if sensors is not None:
            raise ConfigError("plant.sensors", sensors,
                              'only with plant.model = "physical" (the paper plant\'s sensors '
                              "are exact)", source)
        return {"plant": PlantParameters.from_table(values, "plant.", source), "sensors": None}
    return {
        "plant": PhysicalParameters.from_table(values, "plant.", source),
        "sensors": SensorParameters.from_table(
            table(sensors if sensors is not None else {}, "plant.sensors", source),
            "plant.sensors.", source),
    }


def check_physical_start(
    plant: PhysicalParameters, mass: MassProfile, initial_state: State, source: str | None
) -> None:
    """A ConfigError unless the physical corner can carry the load at t = 0 at ride height
    (static pressure between the atmosphere and the supply) and the initial pressure deviation
    leaves the bellow above vacuum."""
    mass_kg = float(mass.mass_kg(0.0))
    area_m2 = Bellow(plant).area_m2(SCALAR_OPS, plant.bellow_initial_height_m)
    static_pa = plant.atmospheric_pressure_pa + (
        mass_kg * plant.gravity_m_s2 - plant.spring_force_at_ride_height_n) / area_m2
    if not plant.atmospheric_pressure_pa < static_pa < plant.supply_pressure_pa:
        gauge_pa = static_pa - plant.atmospheric_pressure_pa
        raise ConfigError(
            "mass", f"{mass_kg:g} kg at t = 0",
            f"the physical corner needs {gauge_pa:.6g} Pa gauge to carry it at ride height; "
            f"it must lie between 0 and the supply's "
            f"{plant.supply_pressure_pa - plant.atmospheric_pressure_pa:g} Pa gauge", source)
    if not static_pa + initial_state[4] > 0.0:
        raise ConfigError(
            "initial_state.bellow_pressure_pa", initial_state[4],
            f"> {-static_pa:g} on the physical corner at {mass_kg:g} kg (the bellow's "
            "absolute pressure must stay above vacuum)", source)


def _field(values: Mapping[str, Any], key: str, default: float, low: float, high: float,
           prefix: str, source: str | None) -> float:
    return number(values.get(key, default), f"{prefix}{key}", low=low, high=high, source=source)


def _road_from_table(values: Any, source: str | None, duration_s: float) -> RoadProfile:
    values = dict(table(values, "road", source))
    kind = choice(
        values.pop("kind", None), "road.kind", ("sine", "flat", "bump", "step", "iso8608"), source
    )
    if kind == "flat":
        reject_unknown_keys(values, (), "road.", source)
        return FlatRoad()
    if kind == "sine":
        reject_unknown_keys(values, ("amplitude_m", "frequency_hz"), "road.", source)
        return SineRoad(
            amplitude_m=_field(values, "amplitude_m", 0.02, 0.0, 0.5, "road.", source),
            frequency_hz=_field(values, "frequency_hz", 1.0, 0.0, 100.0, "road.", source),
        )
    if kind == "bump":
        reject_unknown_keys(
            values, ("amplitude_m", "length_m", "speed_m_s", "start_time_s"), "road.", source
        )
        return BumpRoad(
            amplitude_m=_field(values, "amplitude_m", 0.05, -0.5, 0.5, "road.", source),
            length_m=_field(values, "length_m", 2.0, 0.01, 100.0, "road.", source),
            speed_m_s=_field(values, "speed_m_s", 10.0, 0.01, 100.0, "road.", source),
            start_time_s=_field(values, "start_time_s", 1.0, 0.0, 3600.0, "road.", source),
        )
    if kind == "step":
        reject_unknown_keys(
            values,
            ("amplitude_m", "ramp_length_m", "speed_m_s", "start_time_s", "plateau_length_m"),
            "road.",
            source,
        )
        plateau = values.get("plateau_length_m")
        return StepRoad(
            amplitude_m=_field(values, "amplitude_m", 0.05, -0.5, 0.5, "road.", source),
            ramp_length_m=_field(values, "ramp_length_m", 0.5, 0.01, 100.0, "road.", source),
            speed_m_s=_field(values, "speed_m_s", 10.0, 0.01, 100.0, "road.", source),
            start_time_s=_field(values, "start_time_s", 1.0, 0.0, 3600.0, "road.", source),
            plateau_length_m=None
            if plateau is None
            else _field(values, "plateau_length_m", 1.0, 0.01, 100000.0, "road.", source),
        )
    reject_unknown_keys(values, ("road_class", "speed_m_s", "seed"), "road.", source)
    return Iso8608Road(
        road_class=choice(
            values.get("road_class", "C"), "road.road_class", ("A", "B", "C", "D", "E"), source
        ),
        speed_m_s=_field(values, "speed_m_s", 20.0, 0.5, 70.0, "road.", source),
        duration_s=duration_s,
        seed=integer(values.get("seed", 1), "road.seed", low=0, high=2**31, source=source),
    )


def _mass_from_table(values: Any, source: str | None) -> MassProfile:
    values = dict(table(values, "mass", source))
    kind = choice(values.pop("kind", None), "mass.kind", ("constant", "sine", "step"), source)
    if kind == "constant":
        reject_unknown_keys(values, ("value_kg",), "mass.", source)
        return ConstantMass(_field(values, "value_kg", 550.0, 50.0, 5000.0, "mass.", source))
    if kind == "sine":
        reject_unknown_keys(
            values, ("mean_kg", "amplitude_kg", "angular_frequency_rad_s"), "mass.", source
        )
        return SineMass(
            mean_kg=_field(values, "mean_kg", 550.0, 50.0, 5000.0, "mass.", source),
            amplitude_kg=_field(values, "amplitude_kg", 100.0, 0.0, 1000.0, "mass.", source),
            angular_frequency_rad_s=_field(values, "angular_frequency_rad_s",
                                           3.141592653589793, 0.0, 1000.0, "mass.", source),
        )
    reject_unknown_keys(values, ("initial_kg", "final_kg", "step_time_s"), "mass.", source)
    return StepMass(
        initial_kg=_field(values, "initial_kg", 550.0, 50.0, 5000.0, "mass.", source),
        final_kg=_field(values, "final_kg", 650.0, 50.0, 5000.0, "mass.", source),
        step_time_s=_field(values, "step_time_s", 1.0, 0.0, 3600.0, "mass.", source),
    )


def _initial_state(values: Any, base: State, source: str | None) -> State:
    values = table(values, "initial_state", source)
    reject_unknown_keys(values, tuple(INITIAL_STATE_LIMITS), "initial_state.", source)
    state = list(base)
    for index, (key, (low, high)) in enumerate(INITIAL_STATE_LIMITS.items()):
        if key in values:
            state[index] = _field(values, key, base[index], low, high, "initial_state.", source)
    return tuple(state)  # type: ignore[return-value]
