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


def test_every_registered_controller_has_its_own_line_and_marker() -> None:
    """Told apart without colour: dash pattern, marker and display name are each unique."""
    from pneusus_hil.analysis.figures import style_of
    from pneusus_hil.control.registry import CONTROLLER_NAMES

    styles = [style_of(name) for name in CONTROLLER_NAMES]
    assert len({style.marker for style in styles}) == len(styles)
    assert len({(style.dashes, style.width) for style in styles}) == len(styles)
    assert len({style.name for style in styles}) == len(styles)
    assert style_of("cfc").name == "CFC" and style_of("skyhook").name == "Sky-hook"


@pytest.mark.slow
@pytest.mark.parametrize(("figure_format", "signature"), [("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_vector_formats(tmp_path: Path, figure_format: str, signature: bytes) -> None:
    runs = {"passive": synthetic_run(0.3), "cfc": synthetic_run(2.0)}
    paths = write_figures(runs, KpiSettings(), tmp_path, figure_format=figure_format)
    assert len(paths) == 6 and all(path.suffix == f".{figure_format}" for path in paths)
    assert all(path.read_bytes().startswith(signature) for path in paths)


def test_an_unknown_format_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="allowed png, svg, pdf"):
        write_figures({"passive": synthetic_run(0.3)}, KpiSettings(), tmp_path, "jpg")


@pytest.mark.slow
def test_a_run_that_sets_the_scale_gets_a_zoomed_panel_for_the_others(tmp_path: Path) -> None:
    from pneusus_hil.analysis.figures import _zoom_set

    large, small = synthetic_run(0.3), synthetic_run(3.0)
    large["body_height_m"] = 0.06 * np.sin(2 * math.pi * large["time_s"])
    small["body_height_m"] = 0.0005 * np.sin(2 * math.pi * small["time_s"])
    runs = {"passive": large, "proposed": small, "cfc": synthetic_run(2.0)}
    runs["cfc"]["body_height_m"] = 0.0008 * np.sin(2 * math.pi * runs["cfc"]["time_s"])
    assert _zoom_set(runs, "body_height_m", 1.0) == ["proposed", "cfc"]
    assert _zoom_set({"proposed": small}, "body_height_m", 1.0) == []
