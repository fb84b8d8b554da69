"""Comparison figures: one PNG per quantity, written without a display."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pneusus_hil.analysis.figures import PLOTS, write_figures
from pneusus_hil.analysis.kpi import SERIES_COLUMNS, KpiSettings

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def synthetic_run(decay_1_s: float, nussbaum: bool = False) -> dict[str, np.ndarray]:
    time_s = np.arange(2001) / 500.0  # 4 s at 500 Hz
    run = {name: 0.01 * np.sin(2 * math.pi * time_s) for name in SERIES_COLUMNS}
    run["time_s"] = time_s
    run["tracking_error_m"] = 0.05 * np.exp(-decay_1_s * time_s)
    run["body_height_m"] = run["tracking_error_m"].copy()
    run["valve_voltage_v"] = np.clip(-200.0 * run["tracking_error_m"], -10.0, 10.0)
    if nussbaum:
        run["nussbaum_zeta"] = 2.0 + 0.1 * (1.0 - np.exp(-time_s))
        run["nussbaum_gain"] = run["nussbaum_zeta"] ** 2 * np.cos(run["nussbaum_zeta"])
    return run


@pytest.mark.slow
def test_all_figures_with_a_nussbaum_controller(tmp_path: Path) -> None:
    diverged = synthetic_run(0.5)
    diverged["body_acceleration_m_s2"][1500:] = 1e12  # off scale
    diverged["relative_tire_force"][1800:] = np.nan
    runs = {
        "passive": synthetic_run(0.3),
        "proposed": synthetic_run(3.0, nussbaum=True),
        "paper-literal": diverged,
    }
    paths = write_figures(runs, KpiSettings(), tmp_path / "figures")
    assert len(paths) == len(PLOTS) == 8
    assert [path.name for path in paths] == [plot.file_name for plot in PLOTS]
    for path in paths:
        assert path.parent == tmp_path / "figures"
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE)
        assert len(data) > 10_000  # lines, labels and legend, not an empty canvas


@pytest.mark.slow
def test_nussbaum_figures_only_when_a_run_has_them(tmp_path: Path) -> None:
    runs = {"passive": synthetic_run(0.3), "cfc": synthetic_run(2.0)}
    paths = write_figures(runs, KpiSettings(), tmp_path)
    assert len(paths) == 6
    assert not any("nussbaum" in path.name for path in paths)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_no_run_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no run"):
        write_figures({}, KpiSettings(), tmp_path)


def test_a_diverged_run_is_put_off_scale_not_the_others() -> None:
    from pneusus_hil.analysis.figures import _off_scale

    assert _off_scale({"passive": 5.0, "cfc": 1.0, "literal": 1e9, "nan": math.nan}) == {"literal"}
    assert _off_scale({"passive": 0.0, "ppf": 10.0, "proposed": 10.0}) == set()
    assert _off_scale({"a": 1.0, "b": 50.0, "c": math.inf}) == {"c"}
