"""Sweep specs: axes over dotted scenario paths, ranges, distributions, validation, the plan."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneusus_hil.cli import main
from pneusus_hil.sweep.identity import code_version
from pneusus_hil.sweep.spec import load_sweep, plan_sweep, run_count
from tests.sweep.conftest import BASE_SCENARIO, write_spec

REPOSITORY = Path(__file__).resolve().parents[2]

MIXED = """
name = "mixed"
controllers = ["skyhook"]
rates_hz = [200.0, 500.0]
""" + BASE_SCENARIO.format(duration=0.5) + """
[grid]
road.speed_m_s = [5.0, 20.0]
"controller.skyhook.damper_share" = { start = 0.2, stop = 0.6, step = 0.2 }
mass = [
    { kind = "constant", value_kg = 500.0 },
    { kind = "step", initial_kg = 550.0, final_kg = 700.0, step_time_s = 0.2 },
]

[monte_carlo]
samples = 3
seed = 11
[monte_carlo.axes]
"plant.valve_flow_gain_kg_s_v" = { distribution = "uniform", relative = 0.2 }
plant.pneumatic_stiffness_n_m = { distribution = "normal", std = 100.0 }
"initial_state.body_height_m" = { distribution = "choice", values = [0.0, 0.01] }
"controller.k1" = { distribution = "integers", low = 30, high = 40 }
"""


def test_grid_times_samples_times_rates_times_controllers(tmp_path: Path) -> None:
    spec = load_sweep(write_spec(tmp_path, MIXED))
    assert spec.controllers == ("passive", "skyhook")
    assert [axis.path for axis in spec.grid] == [
        "road.speed_m_s", "controller.skyhook.damper_share", "mass"]
    assert spec.grid[1].values == pytest.approx((0.2, 0.4, 0.6))
    assert run_count(spec) == 2 * 3 * 2 * 3 * 2 * 2
    runs = plan_sweep(spec, code_version())
    assert len(runs) == run_count(spec)
    assert len({run.spec.key for run in runs}) == len(runs)
    first = runs[0]
    assert first.label == "p00-s0" and first.spec.controller == "passive"
    assert first.resolved["road.speed_m_s"] == 5.0
    assert first.resolved["mass.kind"] == "constant" and first.resolved["mass.value_kg"] == 500.0
    # every sample of a grid point has its own passive run on the same resolved scenario
    for run in runs:
        partner = [other for other in runs if other.scenario_key == run.scenario_key]
        assert [other.spec.controller for other in partner] == ["passive", "skyhook"]
        assert all(other.resolved == run.resolved for other in partner)


def test_relative_uniform_is_around_the_base_value_and_seeded(tmp_path: Path) -> None:
    spec = load_sweep(write_spec(tmp_path, MIXED))
    gains = [draw["plant.valve_flow_gain_kg_s_v"] for draw in spec.monte_carlo.draws()]
    assert all(0.0015 * 0.8 <= gain <= 0.0015 * 1.2 for gain in gains)
    assert len(set(gains)) == 3
    assert spec.monte_carlo.draws() == load_sweep(tmp_path / "spec.toml").monte_carlo.draws()
    stiffness = [d["plant.pneumatic_stiffness_n_m"] for d in spec.monte_carlo.draws()]
    assert all(2500.0 < value < 3500.0 for value in stiffness)  # normal around 3000, std 100
    assert {type(d["controller.k1"]) for d in spec.monte_carlo.draws()} == {int}
    runs = plan_sweep(spec, code_version())
    # the same samples at every grid point (common random numbers)
    by_sample = {}
    for run in runs:
        value = run.resolved["plant.valve_flow_gain_kg_s_v"]
        assert by_sample.setdefault(run.sample, value) == value


def test_an_integer_range_stays_integer_and_a_scenario_file_can_be_the_base(
    tmp_path: Path,
) -> None:
    (tmp_path / "base.toml").write_text('base = "iso8608-c"\nduration_s = 0.5\n'
                                        '[road]\nkind = "iso8608"\nroad_class = "B"\n')
    spec = load_sweep(write_spec(tmp_path, """
controllers = ["lqr"]
scenario = "base.toml"
[grid]
"road.seed" = { start = 1, stop = 7, step = 3 }
"""))
    assert spec.grid[0].values == (1, 4, 7)
    runs = plan_sweep(spec, code_version())
    assert [run.resolved["road.seed"] for run in runs[::2]] == [1, 4, 7]
    assert runs[0].resolved["road.road_class"] == "B"
    assert spec.rates_hz == (500.0,)


def test_sensor_path_runs_every_controller_but_passive_through_the_daemon_and_keys_them_apart(
    tmp_path: Path,
) -> None:
    full = load_sweep(write_spec(tmp_path, MIXED))
    sensors = load_sweep(write_spec(tmp_path, "sensor_path = true\n" + MIXED, "sensors.toml"))
    assert not full.sensor_path and sensors.sensor_path
    full_runs, sensor_runs = plan_sweep(full, code_version()), plan_sweep(sensors, code_version())
    assert not any(run.spec.sensor_path for run in full_runs)
    for plain, through in zip(full_runs, sensor_runs, strict=True):
        assert through.spec.sensor_path == (through.spec.controller != "passive")
        # passive, the reference, keeps its full-state key (and stored result); the others
        # are stored apart from their full-state runs
        assert (plain.spec.key == through.spec.key) == (plain.spec.controller == "passive")


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("controllers = ['fuzzy']\n", "controllers = 'fuzzy': allowed: passive"),
        ("controllers = []\n", "controllers = []: must be a non-empty array"),
        ("controllers = ['lqr']\nrates_hz = [10.0]\n", "rates_hz = 10.0: allowed: >= 50"),
        ("controllers = ['lqr']\nsweep = 1\n", "sweep = 1: unknown field"),
        ("controllers = ['lqr']\nscenario = 'moon'\n", "scenario = 'moon': a built-in scenario"),
        ("controllers = ['lqr']\n[scenario]\nduration_s = -1.0\n",
         "scenario.duration_s = -1.0: allowed: >= 0.01"),
        ("controllers = ['lqr']\n[grid]\n'plant.valve_gain' = [1.0]\n",
         "plant.valve_gain = 1.0: unknown field; known:"),
        ("controllers = ['lqr']\n[grid]\n'plant.valve_flow_gain_kg_s_v' = [0.001, 2.0]\n",
         "grid.plant.valve_flow_gain_kg_s_v: plant.valve_flow_gain_kg_s_v = 2.0: allowed: "
         ">= 0 and <= 1"),
        ("controllers = ['lqr']\n[grid]\n'road.speed_m_s' = [5.0]\n",
         "grid.road.speed_m_s = 5.0: the base [scenario] has no road table"),
        ("controllers = ['lqr']\n[grid]\n'duration_s' = 3\n",
         "grid.duration_s = 3: must be an array of values or a range"),
        ("controllers = ['lqr']\n[grid]\n'duration_s' = { start = 1.0, stop = 2.0 }\n",
         "exactly one of count or step"),
        ("controllers = ['lqr']\n[monte_carlo]\nsamples = 0\nseed = 1\n",
         "monte_carlo.samples = 0: allowed: integer in [1, 1000000]"),
        ("controllers = ['lqr']\n[monte_carlo]\nsamples = 2\nseed = 1\n[monte_carlo.axes]\n"
         "'plant.valve_flow_gain_kg_s_v' = { distribution = 'beta' }\n",
         "distribution = 'beta': allowed: uniform, normal"),
        ("controllers = ['lqr']\n" + BASE_SCENARIO.format(duration=0.5)
         + "[monte_carlo]\nsamples = 2\nseed = 1\n[monte_carlo.axes]\n"
         "'mass.value_kg' = { distribution = 'uniform', low = 10.0, high = 600.0 }\n",
         "monte_carlo.axes.mass.value_kg: mass.value_kg = 10.0: allowed: >= 50"),
        ("controllers = ['lqr']\n[monte_carlo]\nsamples = 2\nseed = 1\n[monte_carlo.axes]\n"
         "'road.speed_m_s' = { distribution = 'normal', std = 1.0 }\n",
         "monte_carlo.axes.road.speed_m_s.mean = None: give it"),
        ("controllers = ['lqr']\n[monte_carlo]\nsamples = 2\nseed = 1\n",
         "monte_carlo.axes = {}: name at least one axis"),
        ("controllers = ['lqr']\nsensor_path = 1\n", "sensor_path = 1: must be true or false"),
        ("this = = not toml", "not valid TOML"),
    ],
)
def test_a_bad_spec_is_one_line_and_exit_code_2_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, expected: str
) -> None:
    path = write_spec(tmp_path, content)
    code = main(["sweep", str(path), "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert expected in lines[0]
    assert "Traceback" not in captured.err
    assert not (tmp_path / "out").exists()


def test_a_sample_outside_the_schema_names_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A normal distribution can leave the allowed range: every resolved run is validated."""
    path = write_spec(tmp_path, "controllers = ['lqr']\n" + BASE_SCENARIO.format(duration=0.5) +
                      "[monte_carlo]\nsamples = 200\nseed = 3\n[monte_carlo.axes]\n"
                      "'mass.value_kg' = { distribution = 'normal', mean = 60.0, std = 30.0 }\n")
    assert main(["sweep", str(path), "--dry-run"]) == 2
    line = capsys.readouterr().err.strip()
    assert "run s" in line and ": mass.value_kg = " in line and "allowed: >= 50" in line


@pytest.mark.parametrize(
    ("arguments", "expected"),
    [
        (["--workers", "0"], "--workers = '0': allowed: 1 to 256"),
        (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "not with --scheduler"),
        (["--scheduler", "somewhere"], "--scheduler = 'somewhere': a scheduler address"),
        (["--batch-s", "x"], "--batch-s = 'x': must be a number"),
        (["--max-runs", "-1"], "--max-runs = '-1': allowed"),
    ],
)
def test_bad_options_are_one_line_and_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], arguments: list[str], expected: str
) -> None:
    path = write_spec(tmp_path, "controllers = ['lqr']\n")
    assert main(["sweep", str(path), *arguments]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0]


def test_the_shipped_example_plans_and_fits_in_five_minutes_on_two_workers(
    capsys: pytest.CaptureFixture[str],
) -> None:
    path = REPOSITORY / "scenarios" / "sweep-example.toml"
    assert "sweep" in path.name
    spec = load_sweep(path)
    runs = plan_sweep(spec, code_version())
    assert len(runs) == run_count(spec) > 100
    assert spec.monte_carlo is not None and spec.grid
    estimate_s = sum(run.spec.estimated_s for run in runs)
    assert estimate_s / 2 < 120.0  # measured: 38 s with 2 workers on this machine
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert "every scenario is valid" in capsys.readouterr().out


def test_the_shipped_robustness_sweep_plans_its_360_runs(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """scenarios/sweep-robustness.toml (README, "Off the suite"): 3 road classes x 12 samples x
    2 rates x 5 controllers; every sampled scenario valid (measured: 23 s with 2 workers)."""
    path = REPOSITORY / "scenarios" / "sweep-robustness.toml"
    spec = load_sweep(path)
    runs = plan_sweep(spec, code_version())
    assert len(runs) == run_count(spec) == 360
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert "every scenario is valid" in capsys.readouterr().out


@pytest.mark.parametrize(("name", "runs"), [
    ("sweep-rough-roads.toml", 300), ("sweep-humps-physical.toml", 200)])
def test_the_shipped_rough_road_and_hump_sweeps_plan_their_runs(
    name: str, runs: int, capsys: pytest.CaptureFixture[str],
) -> None:
    """README, "Off the suite": scenarios/sweep-rough-roads.toml (the collapse floor; 2 road
    classes x 30 samples x 5 controllers, measured: 40 s with 2 workers) and
    scenarios/sweep-humps-physical.toml (table-top humps; 40 humps x 5 controllers on the
    physical corner, 97 s): every sampled scenario valid."""
    path = REPOSITORY / "scenarios" / name
    spec = load_sweep(path)
    assert len(plan_sweep(spec, code_version())) == run_count(spec) == runs
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert "every scenario is valid" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["sweep-bumps.toml", "sweep-bumps-physical.toml"])
def test_the_shipped_bump_sweeps_plan_their_400_runs(
    name: str, capsys: pytest.CaptureFixture[str],
) -> None:
    """scenarios/sweep-bumps*.toml (README, "Off the suite"): 80 bumps and potholes x 5
    controllers, every sampled scenario valid (on the physical corner: every load carried at
    ride height by its supply; measured: 53 s and 143 s with 2 workers)."""
    path = REPOSITORY / "scenarios" / name
    spec = load_sweep(path)
    assert len(plan_sweep(spec, code_version())) == run_count(spec) == 400
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert "every scenario is valid" in capsys.readouterr().out


@pytest.mark.parametrize(("name", "runs"), [
    ("sweep-plant-mismatch.toml", 160), ("sweep-plant-mismatch-physical.toml", 300)])
def test_the_shipped_plant_mismatch_sweeps_plan_their_runs(
    name: str, runs: int, capsys: pytest.CaptureFixture[str],
) -> None:
    """scenarios/sweep-plant-mismatch*.toml (README, "Off the suite"): 16 quarter cars the
    controllers do not know x classes B and D x 5 controllers (measured: 36 s with 2 workers,
    70 s through the sensor path), and 20 physical corners x classes B-D x 5 controllers through
    the sensor path (206 s): every sampled scenario valid (on the physical corner: every load
    carried at ride height by its sampled supply)."""
    path = REPOSITORY / "scenarios" / name
    spec = load_sweep(path)
    assert len(plan_sweep(spec, code_version())) == run_count(spec) == runs
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert "every scenario is valid" in capsys.readouterr().out
