"""Scenarios: plant, road, load profile, initial state and duration of a closed-loop run.

Built-in scenarios are available by name (``paper``, ``iso8608-c``, ``bump``); a TOML file
describes others with validated fields (see ``scenarios/example.toml``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plant_emulator.faults import FaultSpec, faults_from_toml
from plant_emulator.model import State
from plant_emulator.parameters import PlantParameters
from plant_emulator.profiles import ConstantMass, MassProfile, SineMass, StepMass
from plant_emulator.road import RoadProfile, SineRoad
from pneusus_hil.config import (
    choice,
    load_toml,
    number,
    reject_unknown_keys,
    table,
    text,
)
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.errors import ConfigError


@dataclass(frozen=True)
class Scenario:
    """Everything a closed-loop run needs besides the controller and its rate.

    Attributes:
        name: short identifier used in file names and tables.
        plant: physical parameters of the quarter car.
        road: road profile z_r(t).
        mass: sprung-mass profile m_s(t).
        initial_state: (z_s m, z_s' m/s, z_u m, z_u' m/s, P_as Pa) at t = 0.
        duration_s: simulated time.
        controller: controller parameters (gains, funnel, nominal model).
        maximum_plant_step_s: longest RK4 substep of the plant integration.
        faults: the fault schedule of the plant emulator (``[[faults]]``, see
            :mod:`plant_emulator.faults`); the offline loop ignores it.
    """

    name: str
    plant: PlantParameters = field(default_factory=PlantParameters)
    road: RoadProfile = field(default_factory=SineRoad)
    mass: MassProfile = field(default_factory=SineMass)
    initial_state: State = (0.05, 0.0, 0.0, 0.0, 0.5e5)
    duration_s: float = 10.0
    controller: ControllerParameters = field(default_factory=ControllerParameters)
    maximum_plant_step_s: float = 1e-3
    faults: tuple[FaultSpec, ...] = ()


def paper_scenario() -> Scenario:
    """Section IV: 0.02 m 1 Hz sine road, m_s = 550 + 100 sin(pi t), x1(0) = 0.05 m, 10 s."""
    return Scenario(name="paper")


def iso8608_scenario(road_class: str = "C", speed_m_s: float = 20.0, seed: int = 1) -> Scenario:
    """ISO 8608 random road at ``speed_m_s``, x1(0) = 0, constant 550 kg, 10 s."""
    from plant_emulator.road import Iso8608Road

    road = Iso8608Road(road_class=road_class, speed_m_s=speed_m_s, duration_s=10.0, seed=seed)
    return Scenario(
        name=f"iso8608-{road_class.lower()}",
        road=road,
        mass=ConstantMass(550.0),
        initial_state=(0.0, 0.0, 0.0, 0.0, 0.5e5),
    )


def bump_scenario() -> Scenario:
    """A 0.05 m, 2 m long cosine bump at 10 m/s from t = 1 s, constant mass, x1(0) = 0, 5 s."""
    from plant_emulator.road import BumpRoad

    return Scenario(
        name="bump",
        road=BumpRoad(amplitude_m=0.05, length_m=2.0, speed_m_s=10.0, start_time_s=1.0),
        mass=ConstantMass(550.0),
        initial_state=(0.0, 0.0, 0.0, 0.0, 0.5e5),
        duration_s=5.0,
    )


BUILTIN_SCENARIOS = {
    "paper": paper_scenario,
    "iso8608-c": iso8608_scenario,
    "bump": bump_scenario,
}


def resolve_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or one read from a TOML file path."""
    if name_or_path in BUILTIN_SCENARIOS:
        return BUILTIN_SCENARIOS[name_or_path]()
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return load_scenario(path)
    allowed = ", ".join(BUILTIN_SCENARIOS)
    raise ConfigError("scenario", name_or_path, f"allowed: {allowed}, or a path to a .toml file")


_TOP_LEVEL = (
    "name", "base", "duration_s", "plant", "road", "mass", "initial_state", "controller", "faults"
)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file; every field is validated and unknown fields are rejected."""
    return scenario_from_mapping(load_toml(path), str(path), Path(path).stem)


def scenario_from_mapping(values: Any, source: str | None, default_name: str) -> Scenario:
    """A scenario from a table of the scenario-file schema (``source`` names it in errors)."""
    values = table(values, "scenario", source)
    reject_unknown_keys(values, _TOP_LEVEL, "", source)
    base_name = choice(values.get("base", "paper"), "base", tuple(BUILTIN_SCENARIOS), source)
    base = BUILTIN_SCENARIOS[base_name]()
    plant = base.plant
    if "plant" in values:
        plant = PlantParameters.from_table(
            table(values["plant"], "plant", source), "plant.", source
        )
    controller = base.controller
    if "controller" in values:
        controller = ControllerParameters.from_table(values["controller"], "controller.", source)
    duration_s = number(
        values.get("duration_s", base.duration_s),
        "duration_s",
        low=0.01,
        high=3600.0,
        source=source,
    )
    road = _road_from_table(values["road"], source, duration_s) if "road" in values else base.road
    mass = _mass_from_table(values["mass"], source) if "mass" in values else base.mass
    initial = base.initial_state
    if "initial_state" in values:
        initial = _initial_state_from_table(values["initial_state"], initial, source)
    faults = faults_from_toml(values["faults"], source) if "faults" in values else base.faults
    return Scenario(
        name=text(values.get("name", default_name), "name", source),
        plant=plant,
        road=road,
        mass=mass,
        initial_state=initial,
        duration_s=duration_s,
        controller=controller,
        faults=faults,
    )


def _road_from_table(values: Any, source: str, duration_s: float) -> RoadProfile:
    from plant_emulator.road import BumpRoad, FlatRoad, Iso8608Road

    values = dict(table(values, "road", source))
    kind = choice(
        values.pop("kind", None), "road.kind", ("sine", "flat", "bump", "iso8608"), source
    )
    if kind == "flat":
        reject_unknown_keys(values, (), "road.", source)
        return FlatRoad()
    if kind == "sine":
        reject_unknown_keys(values, ("amplitude_m", "frequency_hz"), "road.", source)
        return SineRoad(
            amplitude_m=number(
                values.get("amplitude_m", 0.02),
                "road.amplitude_m",
                low=0.0,
                high=0.5,
                source=source,
            ),
            frequency_hz=number(
                values.get("frequency_hz", 1.0),
                "road.frequency_hz",
                low=0.0,
                high=100.0,
                source=source,
            ),
        )
    if kind == "bump":
        reject_unknown_keys(
            values, ("amplitude_m", "length_m", "speed_m_s", "start_time_s"), "road.", source
        )
        return BumpRoad(
            amplitude_m=number(
                values.get("amplitude_m", 0.05),
                "road.amplitude_m",
                low=0.0,
                high=0.5,
                source=source,
            ),
            length_m=number(
                values.get("length_m", 2.0), "road.length_m", low=0.01, high=100.0, source=source
            ),
            speed_m_s=number(
                values.get("speed_m_s", 10.0), "road.speed_m_s", low=0.01, high=100.0, source=source
            ),
            start_time_s=number(
                values.get("start_time_s", 1.0),
                "road.start_time_s",
                low=0.0,
                high=3600.0,
                source=source,
            ),
        )
    reject_unknown_keys(values, ("road_class", "speed_m_s", "seed"), "road.", source)
    return Iso8608Road(
        road_class=choice(
            values.get("road_class", "C"), "road.road_class", ("A", "B", "C", "D", "E"), source
        ),
        speed_m_s=number(
            values.get("speed_m_s", 20.0), "road.speed_m_s", low=0.5, high=70.0, source=source
        ),
        duration_s=duration_s,
        seed=int(number(values.get("seed", 1), "road.seed", low=0, high=2**31, source=source)),
    )


def _mass_from_table(values: Any, source: str) -> MassProfile:
    values = dict(table(values, "mass", source))
    kind = choice(values.pop("kind", None), "mass.kind", ("constant", "sine", "step"), source)
    bounds = {"low": 50.0, "high": 5000.0, "source": source}
    if kind == "constant":
        reject_unknown_keys(values, ("value_kg",), "mass.", source)
        return ConstantMass(number(values.get("value_kg", 550.0), "mass.value_kg", **bounds))
    if kind == "sine":
        reject_unknown_keys(
            values, ("mean_kg", "amplitude_kg", "angular_frequency_rad_s"), "mass.", source
        )
        return SineMass(
            mean_kg=number(values.get("mean_kg", 550.0), "mass.mean_kg", **bounds),
            amplitude_kg=number(
                values.get("amplitude_kg", 100.0),
                "mass.amplitude_kg",
                low=0.0,
                high=1000.0,
                source=source,
            ),
            angular_frequency_rad_s=number(
                values.get("angular_frequency_rad_s", 3.141592653589793),
                "mass.angular_frequency_rad_s",
                low=0.0,
                high=1000.0,
                source=source,
            ),
        )
    reject_unknown_keys(values, ("initial_kg", "final_kg", "step_time_s"), "mass.", source)
    return StepMass(
        initial_kg=number(values.get("initial_kg", 550.0), "mass.initial_kg", **bounds),
        final_kg=number(values.get("final_kg", 650.0), "mass.final_kg", **bounds),
        step_time_s=number(
            values.get("step_time_s", 1.0), "mass.step_time_s", low=0.0, high=3600.0, source=source
        ),
    )


def _initial_state_from_table(values: Any, base: State, source: str) -> State:
    values = table(values, "initial_state", source)
    names = (
        "body_height_m",
        "body_velocity_m_s",
        "wheel_height_m",
        "wheel_velocity_m_s",
        "bellow_pressure_pa",
    )
    reject_unknown_keys(values, names, "initial_state.", source)
    limits = ((-0.2, 0.2), (-5.0, 5.0), (-0.2, 0.2), (-5.0, 5.0), (-5e5, 1e6))
    state = list(base)
    for index, (key, (low, high)) in enumerate(zip(names, limits, strict=True)):
        if key in values:
            state[index] = number(
                values[key], f"initial_state.{key}", low=low, high=high, source=source
            )
    return tuple(state)  # type: ignore[return-value]
