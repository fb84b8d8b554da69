"""Issue 2 acceptance on the paper scenario, in simulated time.

The proposed controller (default variant) at 1 kHz and 200 Hz: no PPF violation over 10 s,
|e1| <= rho_inf from t <= 1.5 s on, max |RSD| < 1 after 0.1 s, max |RTF| < 1 and a W(s)-weighted
RMS body acceleration at least 70 % below passive. Every controller stays finite; the
paper-literal variant's divergence is detected and reported with its time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.registry import COMPARISON_CONTROLLERS, make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for, run_comparison
from pneusus_hil.sim.scenario import paper_scenario

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

SCENARIO = paper_scenario()


@pytest.fixture(scope="module", params=[1000.0, 200.0], ids=["1kHz", "200Hz"])
def comparison(request: pytest.FixtureRequest):
    return run_comparison(SCENARIO, COMPARISON_CONTROLLERS, request.param)


def test_proposed_meets_the_papers_claims(comparison) -> None:
    proposed = comparison.kpis["proposed"]
    passive = comparison.kpis["passive"]
    assert proposed["ppf_violation_samples"] == 0
    assert proposed["ppf_min_margin_m"] > 0.0
    assert proposed["settling_time_s"] <= 1.5
    assert proposed["max_abs_rsd_after_skip"] < 1.0
    assert proposed["max_abs_rtf"] < 1.0
    reduction = (
        1.0 - proposed["rms_acceleration_paper_w_m_s2"] / passive["rms_acceleration_paper_w_m_s2"]
    )
    assert reduction >= 0.70
    assert math.isnan(proposed["divergence_time_s"])


def test_every_controller_stays_finite_and_within_the_valve_range(comparison) -> None:
    for name, run in comparison.runs.items():
        assert run.divergence_time_s is None, name
        assert len(run.series["time_s"]) == round(SCENARIO.duration_s * comparison.rate_hz) + 1
        for column, values in run.series.items():
            assert np.all(np.isfinite(values)), (name, column)
        assert (
            np.max(np.abs(run.series["valve_voltage_v"])) <= SCENARIO.controller.saturation_bound_v
        )


def test_passive_violates_the_funnel_and_active_control_helps(comparison) -> None:
    """The comparison is not vacuous: passive leaves the funnel, the others reduce comfort RMS."""
    passive = comparison.kpis["passive"]
    assert passive["ppf_violation_samples"] > 0
    for name in ("backstepping", "cfc", "ppf", "proposed"):
        assert (
            comparison.kpis[name]["rms_acceleration_iso_wk_m_s2"]
            < 0.5 * passive["rms_acceleration_iso_wk_m_s2"]
        )


def test_proposed_also_works_at_500_hz() -> None:
    run = run_closed_loop(SCENARIO, make_controller("proposed", SCENARIO.controller, 500.0), 500.0)
    kpis = compute_kpis(run.series, kpi_settings_for(SCENARIO), run.divergence_time_s)
    assert kpis["ppf_violation_samples"] == 0 and kpis["settling_time_s"] <= 1.5


def test_paper_literal_divergence_is_reported_with_its_time_not_raised() -> None:
    controller = make_controller("proposed_paper_literal", SCENARIO.controller, 1000.0)
    run = run_closed_loop(SCENARIO, controller, 1000.0)
    assert run.divergence_time_s is not None
    assert 0.0 < run.divergence_time_s < SCENARIO.duration_s
    assert run.divergence_reason
    kpis = compute_kpis(run.series, kpi_settings_for(SCENARIO), run.divergence_time_s)
    assert kpis["divergence_time_s"] == pytest.approx(run.divergence_time_s)
    assert np.all(np.isfinite(run.series["valve_voltage_v"]))
