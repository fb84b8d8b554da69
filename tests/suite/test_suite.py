"""The road suite: definition, jobs, comparison with passive, reports and the CLI."""

from __future__ import annotations

import csv
import json
import math
import pickle
from pathlib import Path

import pytest

from plant_emulator.model import QuarterCar
from plant_emulator.physical_corner import PhysicalCorner
from plant_emulator.plants import make_plant
from pneusus_hil.cli import main
from pneusus_hil.control.registry import CONTROLLER_NAMES
from pneusus_hil.errors import ConfigError
from pneusus_hil.suite.definition import (
    RoadCase,
    builtin_suite,
    bump_case,
    iso8608_case,
    load_suite,
    quick_suite,
)
from pneusus_hil.suite.report import markdown_summary, write_heatmap
from pneusus_hil.suite.runner import (
    JobResult,
    SuiteJob,
    format_progress,
    plan_jobs,
    run_job,
    run_jobs,
    suite_rows,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DEFAULT_CONTROLLERS = [name for name in CONTROLLER_NAMES if name != "proposed_paper_literal"]


def test_builtin_suite_is_the_issue_list() -> None:
    suite = builtin_suite()
    names = [case.name for case in suite.cases]
    assert len(names) == len(set(names)) == 3 + 27 + 36
    assert names[:3] == ["paper", "mass-step", "weak-valve"]
    assert "bump-8cm-10m-5ms" in names and "iso8608-D-30ms-s3" in names
    weak = suite.cases[2].scenario()
    assert weak.plant.valve_flow_gain_kg_s_v == pytest.approx(0.00105)
    assert weak.controller.nominal.valve_flow_gain_kg_s_v == 0.0015
    step = suite.cases[1].scenario()
    assert (step.mass.mass_kg(0.99), step.mass.mass_kg(1.0)) == (550.0, 700.0)
    bump = bump_case(0.05, 10.0, 5.0).scenario()
    assert bump.initial_state == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert bump.duration_s == pytest.approx(1.0 + 2.0 + 3.0)
    assert bump.road.height_m(1.0 + 1.0) == pytest.approx(0.05)
    road = iso8608_case("B", 30.0, 2).scenario()
    assert (road.road.road_class, road.road.speed_m_s, road.road.seed) == ("B", 30.0, 2)
    assert road.mass.mass_kg(5.0) == 550.0 and road.duration_s == 10.0


def test_quick_suite_covers_every_road_kind() -> None:
    groups = {case.group.split("-")[0] for case in quick_suite().cases}
    full = {case.group.split("-")[0] for case in builtin_suite().cases}
    assert groups == full == {"paper", "mass", "weak", "bump", "iso8608"}


def test_jobs_are_picklable_and_run_the_same_anywhere() -> None:
    case = bump_case(0.02, 2.0, 10.0, start_time_s=0.05, duration_s=0.3)
    job = SuiteJob(case, "skyhook", 500.0)
    copy = pickle.loads(pickle.dumps(job))
    assert copy == job
    direct, again = run_job(job), run_job(copy)
    assert _same(direct.kpis, again.kpis)
    assert direct.divergence_time_s is None
    in_workers = run_jobs([job, SuiteJob(case, "passive", 500.0)], workers=2)
    assert [r.controller for r in in_workers] == ["skyhook", "passive"]
    assert _same(in_workers[0].kpis, direct.kpis)


def _same(first: dict[str, float], second: dict[str, float]) -> bool:
    """Equal KPI dictionaries, NaN equal to NaN."""
    return first.keys() == second.keys() and all(
        first[key] == second[key] or (math.isnan(first[key]) and math.isnan(second[key]))
        for key in first
    )


def test_plan_always_includes_passive_first() -> None:
    suite = quick_suite()
    jobs = plan_jobs(suite, ["lqr", "skyhook"], [500.0, 200.0])
    assert len(jobs) == 2 * len(suite.cases) * 3
    assert [job.controller for job in jobs[:3]] == ["passive", "lqr", "skyhook"]
    assert {job.rate_hz for job in jobs} == {500.0, 200.0}


def _result(case: str, controller: str, wk: float, diverged: bool = False, **kpis) -> JobResult:
    return JobResult(
        case=case, group=case.split("-")[0], controller=controller, rate_hz=500.0,
        kpis={"rms_acceleration_iso_wk_m_s2": wk, "max_abs_rsd_after_skip": 0.5, **kpis},
        divergence_time_s=1.0 if diverged else None,
        divergence_reason="plant state non-finite or runaway" if diverged else "",
    )


def test_rows_compare_with_passive_on_the_same_road() -> None:
    rows = suite_rows([
        _result("a-1", "passive", 2.0),
        _result("a-1", "x", 1.5, funnel_replans=3.0),
        _result("b-1", "passive", 1.0, diverged=True),
        _result("b-1", "x", 0.5),
    ])
    assert [row["wk_change_vs_passive"] for row in rows[:2]] == [0.0, -0.25]
    assert rows[1]["funnel_replans"] == 3.0
    assert math.isnan(rows[0]["funnel_replans"])  # the KPIs do not provide it
    assert math.isnan(rows[3]["wk_change_vs_passive"])  # passive diverged on b-1
    assert rows[2]["diverged"] == 1.0


def test_a_change_that_rounds_to_zero_keeps_its_sign() -> None:
    # Found in the README's table: proposed_road better than passive on 66 of 66 roads but its
    # "worst +0 %" (-0.13 %) read as a tie or a loss.
    rows = suite_rows([
        _result("a-1", "passive", 2.0),
        _result("a-1", "x", 2.0 * (1.0 - 0.0013)),
        _result("a-2", "passive", 2.0),
        _result("a-2", "x", 2.0 * (1.0 + 0.004)),
        _result("a-3", "passive", 2.0),
        _result("a-3", "x", 2.0 * (1.0 - 0.3)),
    ])
    text = markdown_summary(rows, "t")
    assert "| a (3) | +0 % [+0 %, +0 %] | -10 % [-30 %, +0.4 %] |" in text
    assert "worst +0.4 % on a-2." in text
    only_better = markdown_summary([row for row in rows if row["case"] != "a-2"], "t")
    assert "better than passive on 2/2 roads" in only_better
    assert "worst -0.1 % on a-1." in only_better


def test_summary_counts_wins_losses_divergences_and_rsd() -> None:
    rows = suite_rows([
        _result("a-1", "passive", 2.0),
        _result("a-1", "x", 1.0),
        _result("a-2", "passive", 2.0),
        _result("a-2", "x", 3.0, max_abs_rsd_after_skip=1.2),
        _result("a-3", "passive", 2.0),
        _result("a-3", "x", 0.1, diverged=True),
    ])
    text = markdown_summary(rows, "t")
    assert "| a (3) | +0 % [+0 %, +0 %] | +0 % [-50 %, +50 %] |" in text
    assert "| a | 0 / 0 / - | 1 / 1 / - |" in text
    assert ("- **x**: better than passive on 1/3 roads, worse or diverged on 2 (1 diverged); "
            "best of all on 1; worst +50 % on a-2.") in text


def test_heatmap_is_a_png(tmp_path: Path) -> None:
    rows = suite_rows([
        _result("a-1", "passive", 2.0), _result("a-1", "x", 5.0, funnel_replans=2.0),
        _result("b-1", "passive", 2.0), _result("b-1", "x", 1.0, diverged=True),
    ])
    path = write_heatmap(rows, 500.0, tmp_path / "h.png", "t")
    assert path.read_bytes()[:8] == PNG_MAGIC


def test_progress_line_has_count_and_eta() -> None:
    line = format_progress(10, 40, 20.0, _result("a-1", "lqr", 1.0))
    assert line.startswith("[10/40] lqr on a-1 @ 500 Hz")
    assert line.endswith("elapsed 20 s, ETA 1 min 00 s")


SUITE_TOML = """
name = "mine"
controllers = ["passive", "skyhook"]
rates_hz = [250]
[defaults]
duration_s = 0.5
[defaults.mass]
kind = "constant"
value_kg = 600.0
[[case]]
name = "flat"
group = "flat"
road = { kind = "flat" }
[[bump_grid]]
heights_m = [0.01, 0.02, -0.03]
lengths_m = [1.0]
speeds_m_s = [10.0]
start_time_s = 0.1
duration_s = 0.4
[[iso8608_grid]]
classes = ["A"]
speeds_m_s = [15.0]
seeds = [4]
duration_s = 0.3
"""


def test_a_suite_file_defines_roads_controllers_and_rates(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(SUITE_TOML)
    suite = load_suite(path)
    assert suite.name == "mine"
    assert suite.controllers == ("passive", "skyhook") and suite.rates_hz == (250.0,)
    assert [case.name for case in suite.cases] == [
        "flat", "bump-1cm-1m-10ms", "bump-2cm-1m-10ms", "pothole-3cm-1m-10ms",
        "iso8608-A-15ms-s4"]
    flat = suite.cases[0].scenario()
    assert flat.duration_s == 0.5 and flat.mass.mass_kg(0.0) == 600.0
    assert suite.cases[1].scenario().duration_s == 0.4
    pothole = suite.cases[3]
    assert pothole.group == "pothole-3cm"  # a negative height is a pothole
    assert pothole.scenario().road.height_m(0.1 + 0.05) == pytest.approx(-0.03)


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("[[case]]\nname = 'x'\nroad = { kind = 'moon' }\n",
         "case 'x': road.kind = 'moon': allowed: sine, flat, bump, step, iso8608"),
        ("[[case]]\nroad = { kind = 'flat' }\n", "case[0].name = None: must be a string"),
        ("[[bump_grid]]\nheights_m = [0.9]\nlengths_m = [2.0]\nspeeds_m_s = [5.0]\n",
         "bump_grid[0].heights_m = 0.9: allowed: >= -0.5 and <= 0.5"),
        ("[[iso8608_grid]]\nclasses = ['F']\nspeeds_m_s = [5.0]\nseeds = [1]\n",
         "iso8608_grid[0].classes = 'F': allowed: A, B, C, D, E"),
        ("[[iso8608_grid]]\nclasses = ['A']\nspeeds_m_s = [5.0]\nseeds = [1.5]\n",
         "iso8608_grid[0].seeds = 1.5: must be an integer"),
        ("rates_hz = [10]\n[[case]]\nname = 'x'\n", "rates_hz = 10: allowed: >= 50"),
        ("controllers = ['fuzzy']\n[[case]]\nname = 'x'\n", "controllers = 'fuzzy': allowed:"),
        ("roads = 3\n", "roads = 3: unknown field"),
        ("name = 'empty'\n", "a suite needs at least one"),
        ("[[case]]\nname = 'x'\n[[case]]\nname = 'x'\n", "case.name = 'x': must be unique"),
        ("[[case]]\nname = 'x'\n[case.controller.skyhook]\ndamper_share = -1\n",
         "case 'x': controller.skyhook.damper_share = -1"),
        ("this = = not toml", "not valid TOML"),
    ],
)
def test_bad_suite_file_is_one_line_and_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, expected: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(content)
    code = main(["suite", "--suite", str(path), "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert expected in lines[0]
    assert "Traceback" not in captured.err
    if "TOML" not in expected:
        assert str(path) in lines[0]


@pytest.mark.parametrize(
    ("arguments", "expected"),
    [
        (["--controllers", "passive,hinf"], "--controllers = 'hinf': allowed: passive"),
        (["--rate-hz", "500", "10"], "--rate-hz = '10': allowed: 50 to 20000 Hz"),
        (["--jobs", "0"], "--jobs = '0': allowed: 1 to 64"),
        (["--quick", "--suite", "x.toml"], "--quick = True: not with --suite"),
    ],
)
def test_bad_suite_options_are_one_line_and_exit_code_2(
    capsys: pytest.CaptureFixture[str], arguments: list[str], expected: str
) -> None:
    assert main(["suite", *arguments]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0]


def test_a_small_suite_file_runs_with_its_own_controllers_and_rate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(SUITE_TOML)
    assert main(["suite", "--suite", str(path), "--out", str(tmp_path / "o")]) == 0
    document = json.loads((tmp_path / "o" / "suite.json").read_text())
    assert document["metadata"]["rates_hz"] == [250.0]
    assert {row["controller"] for row in document["rows"]} == {"passive", "skyhook"}
    assert (tmp_path / "o" / "heatmap-250hz.png").exists()


@pytest.mark.slow
def test_quick_suite_writes_json_csv_markdown_and_png(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "quick"
    assert main(["suite", "--quick", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "wall time" in captured.out.splitlines()[-1]
    cases = [case.name for case in quick_suite().cases]
    runs = len(cases) * len(DEFAULT_CONTROLLERS)
    assert f"[{runs}/{runs}]" in captured.err and "ETA" in captured.err
    document = json.loads((out / "suite.json").read_text())
    rows = document["rows"]
    assert document["metadata"]["controllers"] == DEFAULT_CONTROLLERS
    assert len(rows) == len(cases) * len(DEFAULT_CONTROLLERS)
    for row in rows:
        assert "rms_acceleration_iso_wk_m_s2" in row and "funnel_replans" in row
        if row["controller"] == "passive":
            assert row["wk_change_vs_passive"] == 0.0
    by_key = {(row["case"], row["controller"]): row for row in rows}
    assert by_key[("paper", "skyhook")]["wk_change_vs_passive"] < -0.5
    with (out / "suite.csv").open() as handle:
        table = list(csv.DictReader(handle))
    assert len(table) == len(rows)
    assert table[0]["case"] == "paper" and "wk_change_vs_passive" in table[0]
    summary = (out / "summary.md").read_text()
    for case in quick_suite().cases:
        assert f"| {case.group} (1) |" in summary
    assert "- **lqr**:" in summary
    assert (out / "heatmap-500hz.png").read_bytes()[:8] == PNG_MAGIC


def test_road_case_errors_name_the_case() -> None:
    case = RoadCase("odd", "x", {"road": {"kind": "bump", "length_m": -1.0}})
    with pytest.raises(Exception, match=r"case 'odd': road\.length_m = -1\.0"):
        case.scenario()


def test_the_shipped_example_suite_loads() -> None:
    path = Path(__file__).resolve().parents[2] / "scenarios" / "suite-example.toml"
    suite = load_suite(path)
    assert len(suite.cases) == 6 and suite.controllers == ("passive", "cfc", "skyhook", "lqr")
    heavy = next(case for case in suite.cases if case.name == "paper-heavy").scenario()
    assert heavy.mass.mass_kg(0.0) == 650.0 and heavy.controller.skyhook.damper_share == 0.3


def test_several_rates_in_one_option() -> None:
    from pneusus_hil.cli.suite import _rates

    assert _rates(["500,1000", "200", "500"], None) == [500.0, 1000.0, 200.0]
    assert _rates(None, (250.0,)) == [250.0]
    assert _rates(None, None) == [500.0]


def test_every_builtin_suite_exists_on_the_physical_plant_with_the_same_roads() -> None:
    for name in ("builtin", "quick"):
        paper, physical = load_suite(name), load_suite(f"{name}-physical")
        assert physical.name == f"{name}-physical" and paper.name == name
        assert [(c.name, c.group) for c in physical.cases] == [
            (c.name, c.group) for c in paper.cases]
        for paper_case, physical_case in zip(paper.cases, physical.cases, strict=True):
            paper_scenario, physical_scenario = paper_case.scenario(), physical_case.scenario()
            assert paper_scenario.plant_model == "paper"
            assert physical_scenario.plant_model == "physical"
            for field in ("road", "mass", "initial_state", "duration_s", "controller"):
                assert getattr(paper_scenario, field) == getattr(physical_scenario, field)
    weak = {case.name: case.scenario() for case in load_suite("quick-physical").cases}[
        "weak-valve"]
    assert weak.plant.valve_sonic_conductance_m3_s_pa == pytest.approx(0.7 * 1.65e-8)
    assert builtin_suite() == load_suite("builtin")  # the paper suite is the one it was


def test_a_suite_file_chooses_the_plant_for_cases_and_grids(tmp_path: Path) -> None:
    path = tmp_path / "plants.toml"
    path.write_text(
        'plant = "physical"\n'
        "[[case]]\nname = 'flat'\nroad = { kind = 'flat' }\nduration_s = 0.5\n"
        "[[case]]\nname = 'paper-flat'\nroad = { kind = 'flat' }\nduration_s = 0.5\n"
        "plant = { model = 'paper' }\n"
        "[[case]]\nname = 'stiff'\nroad = { kind = 'flat' }\nduration_s = 0.5\n"
        "plant = { suspension_stiffness_n_m = 18000.0 }\n"
        "[[bump_grid]]\nheights_m = [0.01]\nlengths_m = [1.0]\nspeeds_m_s = [10.0]\n"
        "[[iso8608_grid]]\nclasses = ['A']\nspeeds_m_s = [15.0]\nseeds = [4]\nplant = 'paper'\n")
    models = {case.name: case.scenario().plant_model for case in load_suite(path).cases}
    assert models == {"flat": "physical", "paper-flat": "paper", "stiff": "physical",
                      "bump-1cm-1m-10ms": "physical", "iso8608-A-15ms-s4": "paper"}
    stiff = {case.name: case for case in load_suite(path).cases}["stiff"].scenario()
    assert stiff.plant.suspension_stiffness_n_m == 18000.0
    for content, field in (('plant = "steam"\n[[case]]\nname = "x"\n', "plant"),
                           ("[[bump_grid]]\nheights_m = [0.01]\nlengths_m = [1.0]\n"
                            "speeds_m_s = [10.0]\nplant = 'x'\n", "bump_grid[0].plant")):
        path.write_text(content)
        with pytest.raises(ConfigError) as error:
            load_suite(path)
        assert error.value.field == field and "allowed: paper, physical" in str(error.value)


@pytest.mark.slow
def test_the_quick_suite_runs_on_the_physical_plant(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "quick-physical"
    assert main(["suite", "--suite", "quick-physical", "--controllers", "passive,skyhook,lqr",
                 "--out", str(out)]) == 0
    rows = json.loads((out / "suite.json").read_text())["rows"]
    assert len(rows) == 5 * 3
    assert all(row["divergence_time_s"] is None for row in rows)
    by_key = {(row["case"], row["controller"]): row for row in rows}
    assert by_key[("paper", "skyhook")]["wk_change_vs_passive"] < -0.3
# --- the sensor path (--sensor-path) -----------------------------------------------------


def test_sensor_path_plan_adds_a_run_after_each_full_state_run_but_passives() -> None:
    suite = quick_suite()
    jobs = plan_jobs(suite, ["lqr", "proposed_road"], [500.0], sensor_path=True)
    assert len(jobs) == len(suite.cases) * (1 + 2 * 2)
    assert [(job.controller, job.sensor_path) for job in jobs[:5]] == [
        ("passive", False), ("lqr", False), ("lqr", True), ("proposed_road", False),
        ("proposed_road", True)]
    assert not any(job.sensor_path for job in plan_jobs(suite, ["lqr"], [500.0]))


def test_a_sensor_path_run_is_stored_under_its_own_key_and_estimates_the_velocities() -> None:
    from pneusus_hil.suite.runner import job_spec

    case = iso8608_case("C", 20.0, 1, duration_s=1.0)
    full, sensor = SuiteJob(case, "skyhook", 500.0), SuiteJob(case, "skyhook", 500.0, True)
    assert job_spec(full).key != job_spec(sensor).key and job_spec(sensor).sensor_path
    result = run_job(sensor)
    assert result.measurement_path == "sensor_path" and not result.error
    assert 0.0 < result.kpis["wheel_velocity_estimation_error"] < 0.3
    assert "wheel_velocity_estimation_error" not in run_job(full).kpis
    assert result.kpis["rms_acceleration_iso_wk_m_s2"] != run_job(full).kpis[
        "rms_acceleration_iso_wk_m_s2"]


def _sensor_result(case: str, controller: str, wk: float, **kpis) -> JobResult:
    result = _result(case, controller, wk, **kpis)
    result.measurement_path = "sensor_path"
    return result


def test_sensor_rows_compare_with_passive_and_with_their_full_state_run() -> None:
    rows = suite_rows([
        _result("a-1", "passive", 2.0),
        _result("a-1", "x", 1.0),
        _sensor_result("a-1", "x", 1.1, body_velocity_estimation_error=0.02,
                       wheel_velocity_estimation_error=0.05),
        _result("b-1", "passive", 2.0),
        _result("b-1", "x", 1.0, diverged=True),
        _sensor_result("b-1", "x", 1.0),
    ])
    assert [row["measurement_path"] for row in rows[:3]] == [
        "full_state", "full_state", "sensor_path"]
    assert rows[2]["wk_change_vs_passive"] == pytest.approx(-0.45)
    assert rows[2]["wk_change_vs_full_state"] == pytest.approx(0.1)
    assert math.isnan(rows[1]["wk_change_vs_full_state"])  # a full-state row
    assert math.isnan(rows[5]["wk_change_vs_full_state"])  # its full-state run diverged
    text = markdown_summary(rows, "t")
    assert "| group (roads) | passive | x | x (sensor) |" in text
    assert "| a | +10 % |" in text  # sensor against full state
    assert "| a | 2.0 % [2.0 %] / 5.0 % [5.0 %] |" in text  # estimation errors
    assert "- **x (sensor)**: better than passive on 2/2 roads" in text


def test_without_sensor_rows_the_summary_and_csv_are_as_before(tmp_path: Path) -> None:
    from pneusus_hil.suite.report import csv_columns

    rows = suite_rows([_result("a-1", "passive", 2.0), _result("a-1", "x", 1.0)])
    assert "wk_change_vs_full_state" not in rows[0]
    assert "wk_change_vs_full_state" not in csv_columns(rows)
    assert "Sensor path against full state" not in markdown_summary(rows, "t")


def test_the_cli_runs_a_suite_through_the_sensor_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(SUITE_TOML)
    out = tmp_path / "o"
    assert main(["suite", "--suite", str(path), "--sensor-path", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "(full state and sensor path)" in captured.err and "(sensor path) on" in captured.err
    document = json.loads((out / "suite.json").read_text())
    assert document["metadata"]["sensor_path"] is True
    paths = {(row["controller"], row["measurement_path"]) for row in document["rows"]}
    assert paths == {("passive", "full_state"), ("skyhook", "full_state"),
                     ("skyhook", "sensor_path")}
    with (out / "suite.csv").open() as handle:
        table = list(csv.DictReader(handle))
    assert {"measurement_path", "wk_change_vs_full_state",
            "wheel_velocity_estimation_error"} <= set(table[0])
    summary = (out / "summary.md").read_text()
    assert "skyhook (sensor)" in summary and "Sensor path against full state" in summary
    assert (out / "heatmap-250hz.png").read_bytes()[:8] == PNG_MAGIC


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [1000.0, 500.0, 200.0])
def test_no_controller_diverges_on_the_quick_suite(rate_hz: float) -> None:
    """Road-ready acceptance: every controller but the paper-literal transcription stays
    finite and bounded on one road of every kind at every supported rate."""
    jobs = plan_jobs(quick_suite(), DEFAULT_CONTROLLERS, [rate_hz])
    results = [run_job(job) for job in jobs]
    assert {result.controller for result in results} == set(DEFAULT_CONTROLLERS)
    for result in results:
        name = f"{result.controller} on {result.case} at {rate_hz:g} Hz"
        assert not result.error, name
        assert result.divergence_time_s is None, f"{name}: {result.divergence_reason}"
        wk = result.kpis["rms_acceleration_iso_wk_m_s2"]
        assert math.isfinite(wk) and wk > 0.0, name
        assert math.isfinite(result.kpis["rms_valve_voltage_v"]), name


@pytest.mark.parametrize(
    ("file_name", "plant"),
    [("suite-robustness.toml", QuarterCar), ("suite-robustness-physical.toml", PhysicalCorner)],
)
def test_the_shipped_robustness_suites_load_with_their_potholes_and_steps(
    file_name: str, plant: type
) -> None:
    path = Path(__file__).resolve().parents[2] / "scenarios" / file_name
    suite = load_suite(path)
    names = [case.name for case in suite.cases]
    assert len(names) == 27 and "pothole-10cm-1m-25ms" in names and "iso-E-10ms" in names
    assert "kerb-down-8cm-5ms" in names and "table-hump-7cm-4m-8ms" in names
    for case in suite.cases:
        scenario = case.scenario()  # every case builds, on its plant
        assert isinstance(make_plant(scenario), plant), case.name


@pytest.mark.parametrize(
    ("file_name", "plant"),
    [("suite-hills.toml", QuarterCar), ("suite-hills-physical.toml", PhysicalCorner)],
)
def test_the_shipped_hill_suites_hold_the_same_five_level_changes(
    file_name: str, plant: type
) -> None:
    path = Path(__file__).resolve().parents[2] / "scenarios" / file_name
    suite = load_suite(path)
    assert [case.name for case in suite.cases] == [
        "hill-up-15cm-20m-10ms", "hill-up-25cm-30m-15ms", "hill-down-30cm-40m-20ms",
        "hill-down-40cm-60m-15ms", "hill-up-50cm-100m-20ms"]
    for case in suite.cases:
        scenario = case.scenario()
        assert isinstance(make_plant(scenario), plant), case.name
        assert scenario.road.height_m(12.0) == pytest.approx(
            {"up": 1.0, "down": -1.0}[case.name.split("-")[1]]
            * float(case.name.split("-")[2].removesuffix("cm")) / 100.0)


@pytest.mark.parametrize(
    ("file_name", "plant"),
    [("suite-sine-sweep.toml", QuarterCar), ("suite-sine-sweep-physical.toml", PhysicalCorner)],
)
def test_the_shipped_sine_sweeps_hold_three_amplitudes_at_twelve_frequencies(
    file_name: str, plant: type
) -> None:
    path = Path(__file__).resolve().parents[2] / "scenarios" / file_name
    suite = load_suite(path)
    assert len(suite.cases) == 36
    assert {case.group for case in suite.cases} == {"sine-3mm", "sine-10mm", "sine-25mm"}
    for case in suite.cases:
        scenario = case.scenario()
        assert isinstance(make_plant(scenario), plant), case.name
        amplitude_mm, frequency_hz = case.name.removeprefix("sine-").split("mm-")
        road = scenario.road
        assert road.frequency_hz == float(frequency_hz.removesuffix("hz")), case.name
        assert road.amplitude_m == pytest.approx(float(amplitude_mm) / 1000.0), case.name


def test_the_shipped_height_noise_suite_puts_the_noise_on_both_heights() -> None:
    path = Path(__file__).resolve().parents[2] / "scenarios" / "suite-height-noise.toml"
    suite = load_suite(path)
    assert len(suite.cases) == 6
    for case in suite.cases:
        std_m = float(case.name.rsplit("-", 1)[1].removesuffix("mm")) / 1000.0
        faults = case.scenario().faults
        assert len(faults) == (2 if std_m else 0), case.name
        assert {fault.channel for fault in faults} <= {"body_height_m", "wheel_height_m"}
        for fault in faults:
            assert fault.kind == "noise" and fault.parameters["std"] == pytest.approx(std_m)
