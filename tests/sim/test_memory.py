"""Offline runs that would not fit in memory are refused before their first step, saying how
much they need (issue "A daemon that never dies ACTIVE", item 8); the estimate stays above the
measured peak."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest

from plant_emulator.stepper import PLANT_COLUMNS
from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.cli import emulator
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller
from pneusus_hil.sim import closed_loop, memory
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for, run_comparison, write_comparison
from pneusus_hil.sim.memory import (
    MemoryEstimate,
    RunTooLargeError,
    count_signal_columns,
    estimate_memory,
    run_rows,
)
from pneusus_hil.sim.scenario import paper_scenario
from tests.cli.conftest import run_in_process
from tests.cli.test_input_hygiene import one_line

GB = 1e9


@pytest.fixture
def sixteen_gigabytes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A machine with 16 GB available, whatever this one has; and no plant stepper may be
    built (the refusal comes before any allocation)."""
    monkeypatch.setattr(memory, "available_memory", lambda: (16_000_000_000, "the test"))

    def no_stepper(*arguments: object, **keywords: object) -> None:
        raise AssertionError("a plant stepper was built: the run was not refused in time")

    monkeypatch.setattr(closed_loop, "PlantStepper", no_stepper)


def test_the_largest_in_range_run_is_refused_with_the_size_it_needs(
        sixteen_gigabytes: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, "simulate", "--rate-hz", "20000", "--duration-s", "3600",
                               "--out", str(tmp_path / "o"))
    signals = count_signal_columns(make_controller("proposed", paper_scenario().controller,
                                                   20000.0))
    columns = 12 + signals + 2 + 24
    one_line(completed,
             f"the run of proposed (3600 s at 20000 Hz) needs about "
             f"{72_000_001 * columns * 8 / 1e9:.1f} GB of memory "
             f"(72,000,001 rows, {columns} float64 columns in all), more than the 12.8 GB it "
             "may use (80 % of 16.0 GB available: the test); shorten the duration or lower the "
             "rate")
    assert not (tmp_path / "o").exists(), "refused before --out is created"


def test_a_comparison_is_refused_for_all_its_runs_together(
        sixteen_gigabytes: None, capsys: pytest.CaptureFixture[str]) -> None:
    """Each of the five runs would fit alone (about 4.9 GB); all five with the figures do not."""
    completed = run_in_process(capsys, "compare", "--rate-hz", "20000", "--duration-s", "600")
    line = one_line(completed, "the comparison of 5 controllers (600 s at 20000 Hz) needs about",
                    "x 5 runs kept together")
    assert "[1/5]" not in completed.stderr
    needed_gb = float(line.split("needs about ")[1].split(" GB")[0])
    assert 30.0 < needed_gb < 50.0  # 39.7 GB: the print figures draw every run twice


def test_the_emulator_is_refused_too(sixteen_gigabytes: None,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    code = emulator.main(["--interface", "virtual", "--rate-hz", "20000", "--duration-s", "3600"])
    assert code == 2
    assert "the emulator run (3600 s at 20000 Hz) needs about" in capsys.readouterr().err


def test_the_suite_is_refused_for_its_largest_run_on_every_worker(
        sixteen_gigabytes: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One 1200 s road at 20 kHz: one worker's run (about 9.8 GB) fits, seven at once do not."""
    from pneusus_hil.cli.suite import _check_jobs
    from pneusus_hil.suite.definition import load_suite
    from pneusus_hil.suite.runner import plan_jobs

    path = tmp_path / "suite.toml"
    path.write_text('[[case]]\nname = "long"\nduration_s = 1200.0\n')
    jobs = plan_jobs(load_suite(path), ["proposed", "cfc", "ppf", "lqr", "skyhook", "cfc"],
                     [20000.0])
    _check_jobs(jobs, 1)
    completed = run_in_process(capsys, "suite", "--suite", str(path), "--rate-hz", "20000",
                               "--jobs", "8", "--out", str(tmp_path / "o"))
    from pneusus_hil.cli.suite import DEFAULT_CONTROLLERS

    workers = min(8, len(DEFAULT_CONTROLLERS))  # one job per controller on the one road
    one_line(completed, f"the suite's largest run on {workers} worker(s) needs about",
             f"x {workers} runs")
    assert not (tmp_path / "o").exists()


def test_a_run_that_fits_is_not_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = paper_scenario()
    controller = make_controller("proposed", scenario.controller, 1000.0)
    signals = count_signal_columns(controller)
    needed = estimate_memory(run_rows(1.0, 1000.0), [signals]).bytes
    monkeypatch.setattr(memory, "available_memory", lambda: (int(needed / 0.8) + 8, "the test"))
    assert run_closed_loop(scenario, controller, 1000.0, duration_s=1.0).series
    monkeypatch.setattr(memory, "available_memory", lambda: (int(needed / 0.8) - 8, "the test"))
    with pytest.raises(RunTooLargeError, match="needs about"):
        run_closed_loop(scenario, controller, 1000.0, duration_s=1.0)


@pytest.mark.parametrize(("duration_s", "rate_hz"), [
    (0.05, 500.0), (10.0, 333.0), (0.3, 1000.0), (1.0, 20000.0), (0.0105, 200.0)])
def test_rows_are_counted_as_the_plant_stepper_counts_them(
        duration_s: float, rate_hz: float) -> None:
    from plant_emulator.stepper import PlantStepper

    stepper = PlantStepper(paper_scenario(), 1.0 / rate_hz, duration_s)
    assert run_rows(duration_s, rate_hz) == stepper.step_count


def test_the_largest_in_range_run_has_72_million_rows() -> None:
    assert run_rows(3600.0, 20000.0) == 72_000_001


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_the_signal_count_is_what_a_run_records(name: str) -> None:
    scenario = paper_scenario()
    controller = make_controller(name, scenario.controller, 500.0)
    series = run_closed_loop(scenario, controller, 500.0, duration_s=0.2).series
    # The loop adds one column of its own: the true tracking error (the controller's e1 is kept
    # as measured_tracking_error_m), one of RESULT_EXTRA_COLUMNS.
    recorded = set(series) - set(PLANT_COLUMNS) - {"tracking_error_m"}
    assert count_signal_columns(controller) == len(recorded)
    assert recorded == {"measured_tracking_error_m" if signal == "tracking_error_m" else signal
                        for signal in controller.signal_names}


@pytest.mark.parametrize(("name", "rate_hz", "duration_s"), [
    ("proposed", 1000.0, 2.0), ("cfc", 2000.0, 2.0), ("lqr", 5000.0, 1.0),
])
def test_the_estimate_is_above_the_measured_peak_of_a_run(
        name: str, rate_hz: float, duration_s: float) -> None:
    scenario = paper_scenario()
    controller = make_controller(name, scenario.controller, rate_hz)
    run_closed_loop(scenario, controller, rate_hz, duration_s=0.05)  # warm-up (caches, imports)
    tracemalloc.start()
    try:
        baseline = tracemalloc.get_traced_memory()[0]
        result = run_closed_loop(scenario, controller, rate_hz, duration_s=duration_s)
        compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
        peak = tracemalloc.get_traced_memory()[1] - baseline
    finally:
        tracemalloc.stop()
    signals = count_signal_columns(controller)
    estimate = estimate_memory(run_rows(duration_s, rate_hz), [signals]).bytes
    assert peak <= estimate <= 2.0 * peak, (peak, estimate)


@pytest.mark.slow
def test_the_estimate_is_above_the_measured_peak_of_a_comparison(tmp_path: Path) -> None:
    scenario = paper_scenario()
    names = ["passive", "cfc"]
    write_comparison(run_comparison(scenario, names, 1000.0, 0.05), tmp_path,
                     kpi_settings_for(scenario))  # warm-up (matplotlib, fonts)
    tracemalloc.start()
    try:
        baseline = tracemalloc.get_traced_memory()[0]
        comparison = run_comparison(scenario, names, 4000.0, 2.0)
        write_comparison(comparison, tmp_path, kpi_settings_for(scenario))
        peak = tracemalloc.get_traced_memory()[1] - baseline
    finally:
        tracemalloc.stop()
    signals = [count_signal_columns(make_controller(n, scenario.controller, 4000.0))
               for n in names]
    estimate = estimate_memory(run_rows(2.0, 4000.0), signals, figures=True).bytes
    assert peak <= estimate <= 2.0 * peak, (peak, estimate)


def test_available_memory_is_the_smaller_of_meminfo_and_the_cgroup_room(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:  8000 kB\nMemFree:  100 kB\nMemAvailable:  4000 kB\n")
    cgroup = tmp_path / "cgroup"
    (cgroup / "bench").mkdir(parents=True)
    (cgroup / "bench" / "memory.max").write_text("3000000\n")
    (cgroup / "bench" / "memory.current").write_text("1000000\n")
    self_cgroup = tmp_path / "self-cgroup"
    self_cgroup.write_text("0::/bench\n")
    monkeypatch.setattr(memory, "MEMINFO", meminfo)
    monkeypatch.setattr(memory, "CGROUP", cgroup)
    monkeypatch.setattr(memory, "SELF_CGROUP", self_cgroup)
    assert memory.available_memory() == (2_000_000, f"the memory limit of the cgroup ({cgroup})")
    (cgroup / "bench" / "memory.max").write_text("max\n")
    assert memory.available_memory() == (4_096_000, "MemAvailable in /proc/meminfo")
    monkeypatch.setattr(memory, "MEMINFO", tmp_path / "absent")
    assert memory.available_memory() == (memory.FALLBACK_AVAILABLE_BYTES,
                                         "a fixed assumption (no /proc/meminfo)")


def test_the_estimate_counts_kept_working_and_figure_columns() -> None:
    kept = (12 + 1 + 2) + (12 + 13 + 2)
    assert estimate_memory(100, [1, 13]) == MemoryEstimate(100, kept + 24, 2)
    assert estimate_memory(100, [1], figures=True).columns == 12 + 1 + 2 + 24 + 96 + 36
    assert MemoryEstimate(72_000_001, 51).bytes == 72_000_001 * 51 * 8
