"""Outputs are written atomically and a full disk is one line (exit code 2): a failure while
writing leaves no half-written file, none of the run's set of files, and every earlier file
untouched (``pneusus_hil.files``)."""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from pneusus_hil import files
from pneusus_hil.cli import emulator
from pneusus_hil.errors import ConfigError
from tests.cli.conftest import run_in_process
from tests.cli.test_input_hygiene import one_line

FULL = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _listing(directory: Path) -> set[str]:
    """Every entry below ``directory`` (hidden ones too), relative."""
    return {path.relative_to(directory).as_posix() for path in directory.rglob("*")}


def _savetxt_failing_after_some_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """np.savetxt writes its first rows, then the disk is full (after the temporary file
    exists and holds data)."""
    original = np.savetxt

    def savetxt(handle: object, matrix: np.ndarray, *arguments: object, **keywords: object
                ) -> None:
        original(handle, matrix[:3], *arguments, **keywords)
        raise FULL

    monkeypatch.setattr(np, "savetxt", savetxt)


# -- the helpers ---------------------------------------------------------------------------------


def test_atomic_file_replaces_the_target_only_when_complete(tmp_path: Path) -> None:
    target = tmp_path / "kpis.json"
    target.write_text("old\n")
    with pytest.raises(OSError), files.atomic_file(target) as temporary:
        temporary.write_text("half")
        assert temporary.parent == tmp_path and temporary.exists()
        raise FULL
    assert target.read_text() == "old\n"
    assert _listing(tmp_path) == {"kpis.json"}, "the temporary file is gone"
    with files.atomic_file(target) as temporary:
        temporary.write_text("new\n")
    assert target.read_text() == "new\n" and _listing(tmp_path) == {"kpis.json"}


def test_an_atomic_file_gets_the_mode_open_would_give(tmp_path: Path) -> None:
    previous = os.umask(0o027)
    try:
        files.write_text_atomically(tmp_path / "a.md", "x")
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / "a.md").stat().st_mode) == 0o640


def test_a_failing_staged_set_leaves_none_of_its_files(tmp_path: Path) -> None:
    (tmp_path / "kpis.md").write_text("earlier run\n")
    with pytest.raises(OSError), files.staged_directory(tmp_path) as staging:
        (staging / "kpis.md").write_text("this run")
        (staging / "kpis.json").write_text("{")
        raise FULL
    assert _listing(tmp_path) == {"kpis.md"}
    assert (tmp_path / "kpis.md").read_text() == "earlier run\n"


def test_a_staged_set_appears_whole(tmp_path: Path) -> None:
    with files.staged_directory(tmp_path / "out") as staging:
        (staging / "a.csv").write_text("a")
        (staging / "sub").mkdir()
        (staging / "sub" / "b.png").write_text("b")
    assert _listing(tmp_path / "out") == {"a.csv", "sub", "sub/b.png"}


def test_writing_outputs_turns_a_full_disk_into_one_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as raised, files.writing_outputs("--out", tmp_path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "x.csv"))
    assert str(raised.value) == (
        f"--out = '{tmp_path}': writing the outputs failed (ENOSPC: No space left on device "
        f"({tmp_path / 'x.csv'})); no file is left half written")


def test_the_shared_check_for_other_commands_names_their_option(tmp_path: Path) -> None:
    from pneusus_hil.cli.options import check_output_directory

    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match=r"^--out = '.*/f': exists and is not a directory$"):
        check_output_directory("--out", tmp_path / "f")
    assert check_output_directory("--out", tmp_path / "new" / "dir") == tmp_path / "new" / "dir"
    assert _listing(tmp_path / "new" / "dir") == set(), "the probe file is removed"


# -- a full disk, on the command line -------------------------------------------------------


def test_a_full_disk_at_the_start_is_one_line_before_the_run(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def write(descriptor: int, data: bytes) -> int:
        raise FULL

    monkeypatch.setattr(files.os, "write", write)
    completed = run_in_process(capsys, "simulate", "--duration-s", "0.05",
                               "--out", str(tmp_path))
    one_line(completed, f"--out = '{tmp_path}'",
             "cannot write a file in it (ENOSPC: No space left on device)")
    assert completed.stdout == "", "nothing was simulated"
    assert _listing(tmp_path) == set()


def test_simulate_on_a_disk_that_fills_while_writing_leaves_no_half_csv(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "proposed.csv").write_text("earlier run\n")
    _savetxt_failing_after_some_rows(monkeypatch)
    completed = run_in_process(capsys, "simulate", "--duration-s", "0.05",
                               "--out", str(tmp_path))
    one_line(completed, f"--out = '{tmp_path}'", "writing the outputs failed (ENOSPC",
             "no file is left half written")
    assert "rms_acceleration_iso_wk_m_s2" in completed.stdout, "the KPIs were printed first"
    assert _listing(tmp_path) == {"proposed.csv"}, "no temporary, no staging, no JSON"
    assert (tmp_path / "proposed.csv").read_text() == "earlier run\n"


def test_compare_on_a_disk_that_fills_at_the_figures_leaves_none_of_its_files(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from matplotlib.figure import Figure

    drawn: list[object] = []
    original = Figure.savefig

    def savefig(self: Figure, path: object, *arguments: object, **keywords: object) -> None:
        if len(drawn) == 2:
            Path(str(path)).write_bytes(b"\x89PNG half")
            raise FULL
        drawn.append(path)
        original(self, path, *arguments, **keywords)

    monkeypatch.setattr(Figure, "savefig", savefig)
    completed = run_in_process(capsys, "compare", "--duration-s", "0.05", "--rate-hz", "200",
                               "--controllers", "passive", "--out", str(tmp_path))
    one_line(completed, "writing the outputs failed (ENOSPC", progress=True)
    assert "| rms_acceleration_iso_wk_m_s2 |" in completed.stdout, "the table was printed first"
    assert len(drawn) == 2 and _listing(tmp_path) == set()


def test_the_emulator_on_a_full_disk_is_one_line_and_leaves_no_results(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _savetxt_failing_after_some_rows(monkeypatch)
    code = emulator.main(["--interface", "virtual", "--channel", "pneusus-outputs", "--timing",
                          "realtime", "--duration-s", "0.04", "--preroll-timeout-s", "0",
                          "--out", str(tmp_path)])
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 2
    assert error.startswith(f"pneusus-emulator: error: --out = '{tmp_path}': writing the "
                            "outputs failed (ENOSPC")
    assert _listing(tmp_path) == set()


def test_a_really_full_tmpfs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The real thing where it can be mounted: a 200 kB tmpfs, first nearly full (the CSV does
    not fit), then full (the probe file does not fit)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.system(f"mount -t tmpfs -o size=200k tmpfs {disk} 2>/dev/null") != 0:
        pytest.skip("cannot mount a tmpfs here (needs root and mount rights)")
    try:
        (disk / "filler").write_bytes(bytes(120 * 1024))
        completed = run_in_process(capsys, "simulate", "--controller", "passive",
                                   "--duration-s", "1", "--rate-hz", "1000", "--out", str(disk))
        one_line(completed, "writing the outputs failed (ENOSPC")
        assert _listing(disk) == {"filler"}
        descriptor = os.open(disk / "more", os.O_WRONLY | os.O_CREAT)
        try:
            with pytest.raises(OSError, match="No space left"):
                while True:
                    os.write(descriptor, bytes(4096))
        finally:
            os.close(descriptor)
        completed = run_in_process(capsys, "simulate", "--controller", "passive",
                                   "--duration-s", "0.05", "--out", str(disk / "sub"))
        one_line(completed, "cannot write a file in it (ENOSPC: No space left on device)")
        assert completed.stdout == ""
    finally:
        os.system(f"umount {disk}")
