"""Every controller honours a moving x_d(t) (constant 1 cm, 0.5 Hz sine), in simulated time.

The road is the paper scenario's (2 cm 1 Hz sine, m_s = 550 + 100 sin(pi t), x1(0) = 0.05 m):
it is what the funnel was designed for, so holding x_d there without leaving the funnel shows
that the reference enters every law correctly while the road and the load still disturb it (a
flat road would test tracking alone). Exactness is checked separately on the nominal plant
(no k_a, no p(t), 550 kg, flat road), where a correct feed-forward leaves only micrometres: a
missing x_d''' leaves 33 um, a missing x_d'' 0.74 mm, alpha1 = x_d - k1 e1 0.29 mm (measured).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant_emulator.profiles import ConstantMass
from plant_emulator.road import FlatRoad
from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import ReferenceSettings
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import paper_scenario

REFERENCES = {
    "constant-1cm": (ReferenceSettings(), 0.01),
    "sine-1cm-0.5Hz": (ReferenceSettings(kind="sine", sine_amplitude_m=0.01,
                                         sine_frequency_hz=0.5), 0.0),
}
PAPER_GAIN_CONTROLLERS = ("backstepping", "cfc", "ppf", "proposed")


def _parameters(reference: ReferenceSettings, offset_m: float) -> ControllerParameters:
    base = ControllerParameters()
    road = dataclasses.replace(base.proposed_road, reference=reference)
    return dataclasses.replace(
        base, reference=reference, desired_height_m=offset_m, proposed_road=road
    )


@pytest.mark.slow
@pytest.mark.parametrize("reference", list(REFERENCES))
@pytest.mark.parametrize("name", [*PAPER_GAIN_CONTROLLERS, "proposed_road"])
def test_every_controller_holds_a_moving_reference_inside_its_funnel(
    name: str, reference: str
) -> None:
    parameters = _parameters(*REFERENCES[reference])
    scenario = dataclasses.replace(paper_scenario(), controller=parameters, duration_s=6.0)
    run = run_closed_loop(scenario, make_controller(name, parameters, 500.0), 500.0)
    kpis = compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)
    assert run.divergence_time_s is None
    assert kpis["ppf_violation_samples"] == 0
    reference_m = run.series["reference_height_m"]
    time_s = run.series["time_s"]
    expected_m = 0.01 if reference == "constant-1cm" else 0.01 * np.sin(np.pi * time_s)
    assert np.allclose(reference_m, expected_m, atol=1e-12)
    if name in PAPER_GAIN_CONTROLLERS:  # settled inside the paper's steady-state bound
        late = time_s >= 3.0
        assert np.max(np.abs(run.series["tracking_error_m"][late])) < (
            parameters.performance.rho_inf_m)
        assert kpis["funnel_replans"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [1000.0, 200.0])
@pytest.mark.parametrize("reference", list(REFERENCES))
@pytest.mark.parametrize("name", ["backstepping", "ppf", "cfc"])
def test_model_based_controllers_track_the_reference_exactly_on_the_nominal_plant(
    name: str, reference: str, rate_hz: float
) -> None:
    parameters = _parameters(*REFERENCES[reference])
    base = paper_scenario()
    plant = dataclasses.replace(
        base.plant, pneumatic_stiffness_n_m=0.0, modelling_error_amplitude_m_s3=0.0
    )
    scenario = dataclasses.replace(
        base, plant=plant, road=FlatRoad(), mass=ConstantMass(550.0), controller=parameters,
        initial_state=(0.0, 0.0, 0.0, 0.0, 0.0), duration_s=4.0,
    )
    run = run_closed_loop(scenario, make_controller(name, parameters, rate_hz), rate_hz)
    late = run.series["time_s"] >= 2.0
    assert np.max(np.abs(run.series["tracking_error_m"][late])) < 5e-6
