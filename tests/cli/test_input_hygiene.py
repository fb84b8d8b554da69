"""Bad files and paths are one line and exit code 2, never a traceback (issue "A daemon that
never dies ACTIVE", items 7 and 9): ``--out``, scenario and TOML files, the daemon's candump
path, run lengths, seeds, huge values and the key file's mode. Replay logs:
``tests/replay/test_replay_input.py``; full disks and atomic writes: ``tests/cli/test_outputs.py``;
memory: ``tests/sim/test_memory.py``."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import pytest

from pneusus_hil.cli import emulator
from pneusus_hil.errors import MAXIMUM_SHOWN_CHARACTERS, ConfigError
from tests.cli.conftest import Completed, run_in_process

#: A short run of every command that takes ``--out`` (the emulator separately: its own main).
OUT_COMMANDS: dict[str, list[str]] = {
    "simulate": ["simulate", "--duration-s", "0.05"],
    "compare": ["compare", "--duration-s", "0.05", "--controllers", "passive"],
    "suite": ["suite", "--quick", "--controllers", "passive"],
    "examples": ["examples", "all"],
}


def one_line(completed: Completed, *expected: str, progress: bool = False) -> str:
    """The single stderr line of a failed command (exit code 2), checked to hold ``expected``;
    with ``progress``, the last line after the run's progress lines (``[1/5] passive: ...``)."""
    assert completed.returncode == 2, (completed.stdout, completed.stderr)
    lines = completed.stderr.strip().splitlines()
    if progress:
        assert all(line.startswith("[") for line in lines[:-1]), completed.stderr
        lines = lines[-1:]
    assert len(lines) == 1, completed.stderr
    assert "Traceback" not in completed.stderr
    for text in expected:
        assert text in lines[0], lines[0]
    return lines[0]


def emulator_in_process(capsys: pytest.CaptureFixture[str], *arguments: str) -> Completed:
    """``pneusus-emulator ARGUMENTS...`` in this process."""
    capsys.readouterr()
    code = emulator.main(["--interface", "virtual", *arguments])
    captured = capsys.readouterr()
    return Completed(code, captured.out, captured.err)


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    path = tmp_path / "results.txt"
    path.write_text("not a directory\n")
    return path


# -- item 7: --out ------------------------------------------------------------------------------


@pytest.mark.parametrize("command", list(OUT_COMMANDS))
def test_an_out_that_is_a_file_is_one_line_before_any_work(
        command: str, a_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, *OUT_COMMANDS[command], "--out", str(a_file))
    one_line(completed, f"--out = '{a_file}'", "exists and is not a directory")
    assert "[1/" not in completed.stderr and completed.stdout == "", "no run before the check"
    assert a_file.read_text() == "not a directory\n"


@pytest.mark.parametrize("command", list(OUT_COMMANDS))
def test_an_out_under_a_file_is_one_line(
        command: str, a_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, *OUT_COMMANDS[command], "--out", str(a_file / "sub"))
    one_line(completed, "--out = ", f"is under {a_file}, which is a file, not a directory")


@pytest.mark.parametrize("root", ["/proc", "/sys"])
@pytest.mark.parametrize("command", list(OUT_COMMANDS))
def test_an_out_under_a_kernel_file_system_is_one_line(
        command: str, root: str, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, *OUT_COMMANDS[command], "--out", f"{root}/pneusus-out")
    one_line(completed, f"--out = '{root}/pneusus-out'", f"is under {root}, a kernel file system")


def test_report_checks_its_out_before_reading_the_run(
        tmp_path: Path, a_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for name in ("emulator_series.csv", "emulator_kpis.json"):
        (run_dir / name).write_text("")
    completed = run_in_process(capsys, "report", str(run_dir), "--out", str(a_file / "x"))
    one_line(completed, "--out = ", "which is a file, not a directory")


def test_an_out_that_cannot_be_written_is_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Root ignores permission bits, so the probe file's creation is made to fail (EACCES)."""
    import pneusus_hil.files as files

    def refuse(*arguments: object, **keywords: object) -> tuple[int, str]:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(files.tempfile, "mkstemp", refuse)
    completed = run_in_process(capsys, *OUT_COMMANDS["simulate"], "--out", str(tmp_path / "o"))
    one_line(completed, "--out = ", "cannot create a file in it (EACCES: Permission denied)")


def test_an_out_on_a_read_only_file_system_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mount_point = tmp_path / "read-only"
    mount_point.mkdir()
    if os.system(f"mount -t tmpfs -o ro,size=64k tmpfs {mount_point} 2>/dev/null") != 0:
        pytest.skip("cannot mount a tmpfs here (needs root and mount rights)")
    try:
        completed = run_in_process(capsys, *OUT_COMMANDS["simulate"],
                                   "--out", str(mount_point / "sub"))
        one_line(completed, "--out = ", "Read-only file system")
    finally:
        os.system(f"umount {mount_point}")


def test_the_emulator_checks_its_out_before_opening_the_bus(
        a_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = emulator_in_process(capsys, "--duration-s", "0.05", "--out", str(a_file))
    assert completed.returncode == 2
    assert completed.stderr.strip() == (
        f"pneusus-emulator: error: --out = '{a_file}': exists and is not a directory")


# -- item 7: scenario and TOML files -----------------------------------------------------------


def test_a_scenario_path_that_is_a_directory_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, "simulate", "--scenario", str(tmp_path),
                               "--out", str(tmp_path / "o"))
    one_line(completed, f"scenario = '{tmp_path}': a directory")


def test_a_scenario_toml_directory_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    directory = tmp_path / "looks-like.toml"
    directory.mkdir()
    completed = run_in_process(capsys, "compare", "--scenario", str(directory))
    one_line(completed, "a directory")


def test_a_toml_file_that_is_not_utf8_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "Stoßdämpfer"\n'.encode("latin-1"))
    completed = run_in_process(capsys, "simulate", "--scenario", str(path))
    one_line(completed, f"file = '{path}'", "not UTF-8 text (byte 0xdf at offset 11)")


@pytest.mark.parametrize("opening", ["[", "{a = "])
def test_a_toml_file_nested_100000_deep_is_one_line(
        opening: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    closing = "]" if opening == "[" else "}"
    path = tmp_path / "deep.toml"
    path.write_text("x = " + opening * 100_000 + "1" + closing * 100_000 + "\n")
    completed = run_in_process(capsys, "simulate", "--scenario", str(path))
    one_line(completed, f"file = '{path}'", "nested too deeply")


def test_a_daemon_config_that_is_not_utf8_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "daemon.toml"
    path.write_bytes(b"[bus]\ninterface = \"virtual\"\n# \xff\n")
    completed = run_in_process(capsys, "run", "--config", str(path))
    one_line(completed, "not UTF-8 text")


# -- item 7: the daemon's candump path (checked by ``run`` before the daemon starts) ------------


def _daemon_config(tmp_path: Path, candump: str) -> Path:
    path = tmp_path / "daemon.toml"
    path.write_text(f'[bus]\ninterface = "virtual"\n[log]\ncandump = "{candump}"\n')
    return path


@pytest.mark.parametrize(("candump", "expected"), [
    ("{file}/bus.log", "is under {file}, which is a file, not a directory"),
    ("/proc/pneusus/bus.log", "is under /proc, a kernel file system"),
    ("{directory}", "is a directory, not a file"),
])
def test_a_candump_path_that_cannot_be_created_is_one_line_before_the_daemon_starts(
        candump: str, expected: str, tmp_path: Path, a_file: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    directory = tmp_path / "a-directory.log"
    directory.mkdir()
    candump = candump.format(file=a_file, directory=directory)
    config = _daemon_config(tmp_path, candump)
    completed = run_in_process(capsys, "run", "--config", str(config), "--duration-s", "0.1")
    one_line(completed, f"{config}: log.candump = '{candump}'", expected.format(file=a_file))
    assert "daemon stopped" not in completed.stdout


def test_a_candump_path_whose_directory_is_missing_is_created(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pneusus_hil.cli.run import check_written_paths
    from pneusus_hil.daemon.config import load_daemon_config

    config = load_daemon_config(_daemon_config(tmp_path, "logs/today/bus.log"))
    check_written_paths(config)
    assert (tmp_path / "logs" / "today").is_dir()
    assert not (tmp_path / "logs" / "today" / "bus.log").exists(), "the file is not created"


# -- item 9: run length -------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["simulate", "compare"])
def test_a_duration_of_a_fraction_of_a_period_is_one_line_naming_both(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, command, "--duration-s", "1e-300", "--rate-hz", "500",
                               "--out", str(tmp_path / "o"))
    one_line(completed, "--duration-s = 1e-300",
             "at least 10 control periods at --rate-hz 500 Hz, i.e. >= 0.02 s")
    assert not (tmp_path / "o").exists(), "refused before --out is created"


def test_ten_periods_are_enough(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, "simulate", "--controller", "passive", "--duration-s",
                               "0.02", "--rate-hz", "500", "--out", str(tmp_path))
    assert completed.returncode == 0, completed.stderr
    assert len((tmp_path / "passive.csv").read_text().splitlines()) == 1 + 11


def test_a_scenario_duration_too_short_for_the_rate_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "short.toml"
    path.write_text("duration_s = 0.01\n")
    completed = run_in_process(capsys, "simulate", "--scenario", str(path), "--rate-hz", "50")
    one_line(completed, "duration_s of scenario short = 0.01",
             "at least 10 control periods at --rate-hz 50 Hz, i.e. >= 0.2 s")


def test_the_emulator_refuses_a_duration_of_a_fraction_of_a_period(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = emulator_in_process(capsys, "--duration-s", "1e-300",
                                    "--out", str(tmp_path / "o"))
    assert completed.returncode == 2
    assert completed.stderr.strip() == (
        "pneusus-emulator: error: --duration-s = 1e-300: at least 10 control periods at "
        "--rate-hz 500 Hz, i.e. >= 0.02 s")


def test_a_suite_road_too_short_for_the_rate_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "suite.toml"
    path.write_text('[[case]]\nname = "blink"\nduration_s = 0.01\n')
    completed = run_in_process(capsys, "suite", "--suite", str(path), "--rate-hz", "200",
                               "--out", str(tmp_path / "o"))
    one_line(completed, "case 'blink': duration_s = 0.01", "--rate-hz 200 Hz")


# -- item 9: seeds ------------------------------------------------------------------------------


@pytest.mark.parametrize(("content", "expected"), [
    ('[road]\nkind = "iso8608"\nseed = 1.5\n',
     "road.seed = 1.5: must be an integer in [0, 2147483648]"),
    ('[road]\nkind = "iso8608"\nseed = 2.0\n', "road.seed = 2.0: must be an integer"),
    ('[[faults]]\nkind = "drop"\nstart_s = 0.0\nend_s = 1.0\nseed = 1.5\n',
     "faults[0].seed = 1.5: must be an integer in [0, 9223372036854775808]"),
])
def test_a_fractional_seed_in_a_scenario_is_one_line(
        content: str, expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "seed.toml"
    path.write_text(content)
    completed = run_in_process(capsys, "simulate", "--scenario", str(path))
    one_line(completed, str(path), expected)


def test_a_fractional_seed_in_a_suite_file_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "suite.toml"
    path.write_text('[[iso8608_grid]]\nclasses = ["A"]\nspeeds_m_s = [10.0]\nseeds = [1.5]\n')
    completed = run_in_process(capsys, "suite", "--suite", str(path))
    one_line(completed, "seeds = 1.5: must be an integer")


def test_a_fractional_emulator_seed_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    completed = emulator_in_process(capsys, "--seed", "1.5")
    assert completed.returncode == 2
    assert completed.stderr.strip() == "pneusus-emulator: error: --seed = '1.5': must be an integer"


# -- item 9: a huge value -----------------------------------------------------------------------


def test_the_error_line_for_a_50_mb_value_is_short() -> None:
    error = ConfigError("duration_s", "y" * 50_000_000, "must be a number", "huge.toml")
    assert str(error) == ("huge.toml: duration_s = '" + "y" * 119
                          + "... (50000000 characters): must be a number")
    assert error.value == "y" * 50_000_000, "the attribute keeps the whole value"


def test_a_long_non_string_value_is_cut_with_the_length_of_its_repr() -> None:
    value = list(range(100_000))
    text = str(ConfigError("plant.mass_kg", value, "must be a number"))
    assert text.startswith("plant.mass_kg = [0, 1, 2, ")
    assert text.endswith(f"... ({len(repr(value))} characters): must be a number")


def test_a_value_of_the_limit_is_shown_whole() -> None:
    value = "v" * (MAXIMUM_SHOWN_CHARACTERS - 2)  # its repr has the two quotes more
    assert str(ConfigError("name", value, "x")) == f"name = '{value}': x"


def test_the_error_line_for_a_huge_value_in_a_scenario_file_is_short(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "huge.toml"
    path.write_text('duration_s = "' + "y" * 2_000_000 + '"\n')
    completed = run_in_process(capsys, "simulate", "--scenario", str(path))
    line = one_line(completed, "duration_s = 'yyyy", "... (2000000 characters): must be a number")
    assert len(line) < 400


def test_the_error_line_for_a_huge_field_name_is_short(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "huge-key.toml"
    path.write_text("[plant]\n" + "k" * 2_000_000 + " = 1\n")
    completed = run_in_process(capsys, "simulate", "--scenario", str(path))
    line = one_line(completed, "plant.kkkk", "... (2000006 characters)", "unknown field")
    assert len(line) < 1000


def test_a_config_error_survives_a_worker_process() -> None:
    """``suite --jobs 2`` raises in a worker: the error must arrive whole, not as a TypeError."""
    error = pickle.loads(pickle.dumps(ConfigError("road.seed", 1.5, "must be an integer", "s")))
    assert isinstance(error, ConfigError)
    assert (error.field, error.value, error.allowed, error.source) == (
        "road.seed", 1.5, "must be an integer", "s")
    assert str(error) == "s: road.seed = 1.5: must be an integer"


# -- item 9: the key file's mode ----------------------------------------------------------------


def test_a_group_readable_key_stops_the_daemon_before_it_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    key = tmp_path / "request.key"
    key.write_text("00" * 16 + "\n")
    key.chmod(0o640)
    config = tmp_path / "daemon.toml"
    config.write_text('[bus]\ninterface = "virtual"\n[security]\nkey_path = "request.key"\n'
                      'freshness_path = "state/freshness.json"\n')
    completed = run_in_process(capsys, "run", "--config", str(config), "--duration-s", "0.1")
    one_line(completed, "security.key_path", "accessible to its group or to other users "
             "(mode 0640); run chmod 600 on it")


def test_emulator_plant_option_is_checked_before_the_bus(tmp_path) -> None:
    import contextlib
    import io

    from pneusus_hil.cli.emulator import main as emulator_main

    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        code = emulator_main(["--plant", "steam", "--interface", "virtual",
                              "--out", str(tmp_path / "o")])
    lines = stderr.getvalue().strip().splitlines()
    assert code == 2 and len(lines) == 1
    assert "--plant = 'steam': allowed: paper, physical" in lines[0]
