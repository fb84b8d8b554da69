"""Suite rows with the bound: shares, the bound's own rows, failed bounds (no solve)."""

from __future__ import annotations

import math

import pytest

from pneusus_hil.analysis.kpi import KPI_DESCRIPTIONS
from pneusus_hil.suite.bound_jobs import BoundJobResult, add_bound_rows
from pneusus_hil.suite.report import markdown_summary, write_heatmap

WK = "rms_acceleration_iso_wk_m_s2"


def _row(case: str, controller: str, wk: float, diverged: bool = False) -> dict:
    kpis = dict.fromkeys(KPI_DESCRIPTIONS, math.nan)
    kpis[WK] = wk
    return {"case": case, "group": "g", "controller": controller, "rate_hz": 200.0,
            "wk_change_vs_passive": wk - 1.0, "funnel_replans": math.nan,
            "diverged": 1.0 if diverged else 0.0, "divergence_reason": "", "wall_time_s": 0.1,
            **kpis}


def _bound(case: str, wk: float, failure: str = "") -> BoundJobResult:
    kpis = dict.fromkeys(KPI_DESCRIPTIONS, math.nan)
    kpis[WK] = wk
    return BoundJobResult(case, "g", 200.0, kpis, failure=failure, improved=not failure,
                          warm_start="lqr", note="a local optimum")


def test_shares_and_bound_rows(tmp_path) -> None:
    rows = [_row("a", "passive", 1.0), _row("a", "lqr", 0.8), _row("a", "ppf", 3.0, True),
            _row("b", "passive", 1.0), _row("b", "lqr", 0.9)]
    results = [_bound("a", 0.5), _bound("b", math.nan, "IPOPT did not converge")]
    out = add_bound_rows(rows, results)
    share = {(r["case"], r["controller"]): r["share_of_achievable"] for r in out}
    assert share[("a", "passive")] == 0.0
    assert share[("a", "lqr")] == pytest.approx(0.4)
    assert math.isnan(share[("a", "ppf")])  # diverged
    assert math.isnan(share[("b", "lqr")])  # no bound on b
    bound_a = next(r for r in out if r["case"] == "a" and r["controller"] == "bound")
    assert bound_a["wk_change_vs_passive"] == pytest.approx(-0.5)
    assert share[("a", "bound")] == 1.0
    summary = markdown_summary(out, "t")
    assert "Share of the achievable improvement" in summary
    assert "no bound on b: IPOPT did not converge" in summary
    assert "**bound**" not in summary  # the bound is not a contestant in wins and losses
    assert "best of all on 2" in summary  # lqr is best of the controllers on both roads
    assert write_heatmap(out, 200.0, tmp_path / "share.png", "t", "share").exists()
