"""Telemetry of ``pneusus-hil demo``: one recording from the daemon and the emulator processes.

Both processes get the same recording id; the daemon sends the blueprint. With the default
``file`` sink each process writes a part under ``OUT/telemetry/`` and, after the run, the parts
and the estimator error become ``OUT/telemetry.rrd`` (:mod:`pneusus_hil.telemetry.merge`).
``url`` sends both to a running viewer; ``spawn`` starts one viewer (127.0.0.1, memory limit)
for both, or says in one line why it could not and runs without telemetry.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

from pneusus_hil.errors import ConfigError
from pneusus_hil.telemetry.sink import SINKS, SinkSettings, spawn_viewer, viewer_executable
from pneusus_hil.telemetry.stream import new_recording_id

RECORDING_FILE = "telemetry.rrd"
PARTS_DIRECTORY = "telemetry"


@dataclass
class DemoTelemetry:
    """The demo's sink and recording id, and what to tell the processes."""

    sink: str
    out_dir: Path
    recording_id: str
    url: str | None = None
    memory_limit: str = "1GB"
    notice: str = ""
    """One line about the sink, printed before the run (e.g. why spawn fell back to off)."""

    @classmethod
    def prepare(cls, sink: str, out_dir: Path, url: str | None = None,
                memory_limit: str = "1GB") -> DemoTelemetry:
        """Validate the options (ConfigError naming the option); spawn the viewer if asked."""
        if sink not in SINKS:
            raise ConfigError("--telemetry", sink, f"allowed: {', '.join(SINKS)}")
        _validate(sink, url, memory_limit)
        telemetry = cls(sink, out_dir, new_recording_id(), url, memory_limit)
        if sink == "spawn":
            viewer, reason = spawn_viewer(memory_limit)
            if reason:
                telemetry.sink, telemetry.notice = "off", f"telemetry off: no viewer: {reason}"
            else:
                telemetry.sink, telemetry.url = "url", viewer
                telemetry.notice = f"telemetry: viewer on {viewer} ({memory_limit})"
        return telemetry

    @property
    def daemon_part(self) -> Path:
        """The daemon's part of the recording (file sink)."""
        return self.out_dir / PARTS_DIRECTORY / "daemon.rrd"

    @property
    def emulator_part(self) -> Path:
        """The emulator's part of the recording (file sink)."""
        return self.out_dir / PARTS_DIRECTORY / "emulator.rrd"

    @property
    def recording_path(self) -> Path:
        """The merged recording (file sink)."""
        return self.out_dir / RECORDING_FILE

    def daemon_table(self) -> str:
        """The ``[telemetry]`` table of the daemon's configuration file."""
        if self.sink == "file":
            return f'\n[telemetry]\nsink = "file"\npath = "{self.daemon_part}"\n'
        if self.sink == "url":
            return f'\n[telemetry]\nsink = "url"\nurl = "{self.url}"\n'
        return ""

    def daemon_arguments(self) -> list[str]:
        """Extra ``pneusus-hil run`` arguments (the daemon sends the blueprint)."""
        return [] if self.sink == "off" else ["--recording-id", self.recording_id]

    def emulator_arguments(self) -> list[str]:
        """Extra ``pneusus-emulator`` arguments."""
        if self.sink == "file":
            sink = ["--telemetry", "file", "--telemetry-path", str(self.emulator_part)]
        elif self.sink == "url":
            sink = ["--telemetry", "url", "--telemetry-url", str(self.url)]
        else:
            return []
        return [*sink, "--recording-id", self.recording_id]

    def finish(self) -> list[str]:
        """After the run: merge the parts (file sink); the lines to print."""
        if self.sink == "url":
            return [f"telemetry:   streamed to the viewer at {self.url} (rows written or lost: "
                    "the daemon's and the emulator's telemetry lines)"]
        if self.sink != "file":
            return []
        from pneusus_hil.telemetry.merge import finish_recording

        result = finish_recording(self.daemon_part, self.emulator_part, self.recording_path,
                                  self.recording_id)
        if result.path is not None:
            with contextlib.suppress(OSError):  # empty once the parts are merged
                self.daemon_part.parent.rmdir()
        if result.path is None:
            parts = " ".join(str(p) for p in (self.daemon_part, self.emulator_part) if p.exists())
            return [f"telemetry:   not merged ({result.problem}); open the parts together: "
                    f"{viewer_executable()} {parts}"]
        return [f"telemetry:   {result.path} (open it with: {viewer_executable()} {result.path})"]


    def mention_parts(self, text: str) -> str:
        """``text`` (a process's report) with each part of the recording that no longer exists
        (merged into :attr:`recording_path`) named as the recording instead, so the demo prints
        only paths that exist."""
        for part in (self.daemon_part, self.emulator_part):
            if not part.exists():
                text = text.replace(f"to file {part}", f"to {self.recording_path}")
        return text


def _validate(sink: str, url: str | None, memory_limit: str) -> None:
    table = {"sink": "url" if sink == "url" else "off", "memory_limit": memory_limit}
    if url is not None:
        table["url"] = url
    try:
        SinkSettings.from_table(table)
    except ConfigError as error:
        option = "--telemetry-url" if error.field == "telemetry.url" else (
            "--telemetry-memory-limit")
        raise ConfigError(option, error.value, error.allowed) from None
