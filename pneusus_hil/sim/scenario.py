"""Scenarios of the offline loop: the plant side (:class:`PlantScenario`) plus the controller.

Built-in scenarios are available by name (``paper``, ``iso8608-c``, ``bump``); a TOML file
describes others with validated fields (see ``scenarios/example.toml``): ``name``, ``base`` (a
built-in scenario to start from), ``duration_s``, the plant-side tables of
:func:`plant_emulator.scenario.plant_fields_from_toml` (``[plant] model = "paper" |
"physical"`` chooses the plant) and ``[controller]``. Every built-in scenario runs on the paper
plant; :func:`with_plant_model` puts any scenario on the other plant (``pneusus-emulator
--plant``), and :func:`daemon_static_pressure` is the ``[static_pressure]`` a daemon on the
scenario's corner is configured with (:func:`daemon_height_noise_m` its sensors' noise).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plant_emulator.parameters import PlantParameters
from plant_emulator.physical_parameters import PhysicalParameters, SensorParameters
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import BumpRoad, Iso8608Road
from plant_emulator.scenario import (
    PLANT_MODELS,
    PLANT_TABLES,
    PlantScenario,
    check_physical_start,
    plant_fields_from_toml,
)
from pneusus_hil.config import choice, load_toml, number, reject_unknown_keys, text
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.estimation.static_pressure import StaticPressureSettings
from pneusus_hil.estimation.velocity import VelocityEstimatorSettings


@dataclass(frozen=True)
class Scenario(PlantScenario):
    """A :class:`PlantScenario` plus what the controllers are given.

    Attributes:
        controller: controller parameters (gains, funnel, nominal model, set point).
    """

    controller: ControllerParameters = field(default_factory=ControllerParameters)


def paper_scenario() -> Scenario:
    """Section IV: 0.02 m 1 Hz sine road, m_s = 550 + 100 sin(pi t), x1(0) = 0.05 m, 10 s."""
    return Scenario(name="paper")


def iso8608_scenario(road_class: str = "C", speed_m_s: float = 20.0, seed: int = 1) -> Scenario:
    """ISO 8608 random road at ``speed_m_s``, x1(0) = 0, constant 550 kg, 10 s."""
    road = Iso8608Road(road_class=road_class, speed_m_s=speed_m_s, duration_s=10.0, seed=seed)
    return Scenario(
        name=f"iso8608-{road_class.lower()}",
        road=road,
        mass=ConstantMass(550.0),
        initial_state=(0.0, 0.0, 0.0, 0.0, 0.5e5),
    )


def bump_scenario() -> Scenario:
    """A 0.05 m, 2 m long cosine bump at 10 m/s from t = 1 s, constant mass, x1(0) = 0, 5 s."""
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
    allowed = ", ".join(BUILTIN_SCENARIOS)
    if path.is_dir():
        raise ConfigError("scenario", name_or_path,
                          f"a directory; give a scenario .toml file or one of {allowed}")
    if path.suffix == ".toml" or path.exists():
        return load_scenario(path)
    raise ConfigError("scenario", name_or_path, f"allowed: {allowed}, or a path to a .toml file")


_TOP_LEVEL = ("name", "base", "duration_s", "controller", *PLANT_TABLES)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file; every field is validated and unknown fields are rejected."""
    return scenario_from_mapping(load_toml(path), str(path), Path(path).stem)


def scenario_from_mapping(values: Mapping[str, Any], source: str | None,
                          default_name: str) -> Scenario:
    """A scenario from already parsed TOML ``values`` (the schema of a scenario file);
    ``source`` names the file in errors, ``default_name`` is the name when none is given."""
    reject_unknown_keys(values, _TOP_LEVEL, "", source)
    base_name = choice(values.get("base", "paper"), "base", tuple(BUILTIN_SCENARIOS), source)
    base = BUILTIN_SCENARIOS[base_name]()
    duration_s = number(
        values.get("duration_s", base.duration_s), "duration_s", low=0.01, high=3600.0,
        source=source,
    )
    changes = plant_fields_from_toml(values, base, duration_s, source)
    if "controller" in values:
        changes["controller"] = ControllerParameters.from_table(
            values["controller"], "controller.", source
        )
    return dataclasses.replace(
        base,
        name=text(values.get("name", default_name), "name", source),
        duration_s=duration_s,
        **changes,
    )


def with_plant_model(scenario: Scenario, model: str, field: str = "plant.model") -> Scenario:
    """``scenario`` on the plant ``model`` (:data:`~plant_emulator.scenario.PLANT_MODELS`):
    unchanged when it is on that plant already, else with that plant's default parameters (and
    the physical corner's default sensors); road, load, start and controller stay. A ConfigError
    naming ``field`` when the model is unknown or the physical corner cannot carry the load."""
    choice(model, field, PLANT_MODELS)
    if scenario.plant_model == model:
        return scenario
    if model == "paper":
        return dataclasses.replace(scenario, plant=PlantParameters(), sensors=None)
    plant = PhysicalParameters()
    check_physical_start(plant, scenario.mass, scenario.initial_state, None)
    return dataclasses.replace(scenario, plant=plant, sensors=SensorParameters())


def daemon_static_pressure(scenario: Scenario) -> StaticPressureSettings:
    """The daemon's ``[static_pressure]`` for the scenario's corner: ``zero`` on the paper plant
    (its gauge pressure is P_as); on the physical corner ``estimated`` with the corner's data
    (area, spring, damper, stops, g: a corner's data sheet, not its load), the default time
    constant."""
    plant = scenario.plant
    if not isinstance(plant, PhysicalParameters):
        return StaticPressureSettings()
    if plant.has_area_table:
        from plant_emulator.ops import SCALAR_OPS
        from plant_emulator.physical import Bellow

        area_m2 = Bellow(plant).area_m2(SCALAR_OPS, plant.bellow_initial_height_m)
    else:
        area_m2 = plant.bellow_area_m2
    return StaticPressureSettings(
        mode="estimated",
        bellow_area_m2=area_m2,
        spring_force_at_ride_height_n=plant.spring_force_at_ride_height_n,
        suspension_stiffness_n_m=plant.suspension_stiffness_n_m,
        suspension_damping_n_s_m=plant.suspension_damping_n_s_m,
        compression_stop_gap_m=plant.compression_stop_gap_m,
        rebound_stop_gap_m=plant.rebound_stop_gap_m,
        bump_stop_stiffness_n_m=plant.bump_stop_stiffness_n_m,
        bump_stop_cubic_stiffness_n_m3=plant.bump_stop_cubic_stiffness_n_m3,
        gravity_m_s2=plant.gravity_m_s2,
    )


def daemon_height_noise_m(scenario: Scenario) -> float:
    """The height-sensor noise (standard deviation, m) a daemon on the scenario's corner is
    configured with (``[estimator] height_noise_m`` and ``[validator] height_noise_m``): the
    corner's sensor data (``plant.sensors.height_noise_std_m``, 0.1 mm by default on the
    physical corner), 0 where the readings are exact (the paper plant; the wire's quantisation
    is modelled by the estimator's own ``height_resolution_m``)."""
    return 0.0 if scenario.sensors is None else scenario.sensors.height_noise_std_m


def daemon_estimation_settings(
    scenario: Scenario,
) -> tuple[ModelBasedEstimatorSettings | None, VelocityEstimatorSettings | None]:
    """The daemon's ``[estimator]`` and ``[validator]`` for the scenario's corner: told its
    height-sensor noise (:func:`daemon_height_noise_m`) and its bump stops (those of
    :func:`daemon_static_pressure`, which a daemon's ``[estimator]`` takes from its
    ``[static_pressure]``), or (None, None), the defaults, where the readings are exact and the
    corner has no stops (the paper plant). The one place the offline sensor path and the
    benchmarks take them from; :func:`daemon_height_noise_tables` and
    :func:`daemon_static_pressure_table` write the same as TOML."""
    noise_m = daemon_height_noise_m(scenario)
    stops = daemon_static_pressure(scenario).bump_stops()
    if noise_m == 0.0 and not stops:
        return None, None
    return (
        ModelBasedEstimatorSettings.from_nominal(scenario.controller.nominal,
                                                 height_noise_m=noise_m, **stops),
        VelocityEstimatorSettings(height_noise_m=noise_m),
    )


def daemon_height_noise_tables(scenario: Scenario) -> str:
    """The daemon's ``[estimator]`` and ``[validator]`` ``height_noise_m`` for the scenario's
    corner (:func:`daemon_height_noise_m`) as TOML, empty where the readings are exact."""
    noise_m = daemon_height_noise_m(scenario)
    if noise_m == 0.0:
        return ""
    line = f"height_noise_m = {noise_m!r}\n"
    return f"[estimator]\n{line}\n[validator]\n{line}"


def daemon_static_pressure_table(scenario: Scenario) -> str:
    """The daemon's ``[static_pressure]`` TOML table for the scenario's corner (what
    :func:`daemon_static_pressure` gives the offline reference), for a daemon config file."""
    settings = daemon_static_pressure(scenario)
    lines = [f'{name} = "{value}"' if isinstance(value, str) else f"{name} = {value!r}"
             for name, value in dataclasses.asdict(settings).items()]
    return "[static_pressure]\n" + "\n".join(lines) + "\n"
