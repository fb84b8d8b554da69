"""The sprung mass identified from heights and pressure (simulated time, the wire's resolution)."""

from __future__ import annotations

import dataclasses

import pytest

from pneusus_hil.control.parameters import ControllerParameters, NominalModel
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.mass import MassIdentificationSettings, MassIdentifier
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.suite.definition import RoadCase, iso8608_case

RATE_HZ = 500.0
NOMINAL = NominalModel()


def _case(road: RoadCase, mass_kg: float) -> RoadCase:
    spec = dict(road.spec)
    spec["mass"] = {"kind": "constant", "value_kg": mass_kg}
    return RoadCase(f"{road.name}-{mass_kg:g}kg", road.group, spec)


def _identified(case: RoadCase, controller: str = "passive",
                settings: MassIdentificationSettings | None = None) -> MassIdentifier:
    """Run ``case`` on the true states and feed 10 um heights and 24 Pa pressure to an
    identifier; returns it at the end."""
    scenario = case.scenario()
    series = run_closed_loop(
        scenario, make_controller(controller, scenario.controller, RATE_HZ), RATE_HZ).series
    identifier = MassIdentifier(
        settings or MassIdentificationSettings(), NOMINAL.sprung_mass_kg,
        NOMINAL.suspension_stiffness_n_m, NOMINAL.suspension_damping_n_s_m,
        NOMINAL.bellow_area_m2, 1.0 / RATE_HZ)
    for body, wheel, pressure in zip(series["body_height_m"], series["wheel_height_m"],
                                     series["bellow_pressure_pa"], strict=True):
        identifier.update(round(body / 1e-5) * 1e-5, round(wheel / 1e-5) * 1e-5,
                          round(pressure / 24.0) * 24.0)
    return identifier


@pytest.mark.parametrize(("mass_kg", "controller"),
                         [(400.0, "passive"), (700.0, "proposed_road"), (550.0, "lqr")])
def test_the_mass_is_found_on_a_rough_road(mass_kg: float, controller: str) -> None:
    """ISO 8608 class B at 20 m/s, 10 s: within 7 % and k_a near the paper plant's 3000 N/m
    (measured: 400 kg passive 403 kg / 2978 N/m, 700 kg under proposed_road 660 kg, which
    holds the body stiller and so excites the fit less, 550 kg under LQR 549 kg)."""
    identifier = _identified(_case(iso8608_case("B", 20.0, 4), mass_kg), controller)
    assert identifier.mass_kg == pytest.approx(mass_kg, rel=0.07)
    assert identifier.stiffness_n_m == pytest.approx(3000.0, rel=0.25)


def test_without_excitation_the_nominal_mass_stays() -> None:
    flat = RoadCase("flat", "flat", {"base": "bump", "duration_s": 5.0, "road": {"kind": "flat"},
                                     "mass": {"kind": "constant", "value_kg": 400.0}})
    assert _identified(flat).mass_kg == pytest.approx(NOMINAL.sprung_mass_kg, rel=0.01)


def test_switched_off_it_is_the_nominal_mass() -> None:
    identifier = _identified(_case(iso8608_case("B", 20.0, 4), 400.0),
                             settings=MassIdentificationSettings(enabled=False))
    assert identifier.mass_kg == NOMINAL.sprung_mass_kg


def test_the_estimator_table_takes_a_mass_sub_table_and_names_bad_fields() -> None:
    settings = ModelBasedEstimatorSettings.from_table(
        {"mass": {"enabled": False, "forgetting_time_s": 8.0}}, ControllerParameters().nominal)
    assert settings.mass == dataclasses.replace(
        MassIdentificationSettings(), enabled=False, forgetting_time_s=8.0)
    for table, field in (({"mass": {"forgetting_time_s": -1.0}},
                          "estimator.mass.forgetting_time_s"),
                         ({"mass": {"enabled": 1}}, "estimator.mass.enabled"),
                         ({"mass": {"colour": 1}}, "estimator.mass.colour"),
                         ({"mass": 3}, "estimator.mass")):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            ModelBasedEstimatorSettings.from_table(table, ControllerParameters().nominal)
