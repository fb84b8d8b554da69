"""Where telemetry goes, and the checks that keep an absent viewer from stalling anything.

Sinks: ``off``; ``file`` (an ``.rrd``, never blocks); ``url`` (a running viewer's gRPC
endpoint, ``rerun+http://HOST:PORT/proxy``); ``spawn`` (start a viewer bound to 127.0.0.1 with
an explicit memory limit, then connect to it). A gRPC sink to a viewer that is not there blocks
Rerun's logging after some tens of MB, so every gRPC sink is checked first with one TCP connect
of :data:`REACHABILITY_TIMEOUT_S`; an unreachable viewer or a missing display turns the sink
off with a reason, and the rows are counted as lost instead of buffered.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from pneusus_hil import config as helpers
from pneusus_hil.errors import ConfigError

SINKS: tuple[str, ...] = ("off", "file", "url", "spawn")
SINK_DESCRIPTIONS: dict[str, str] = {
    "off": "no telemetry",
    "file": "write a Rerun recording (.rrd) to open later with `rerun FILE` (never blocks)",
    "url": "stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy (checked "
    "before connecting; an absent viewer costs rows, never the loop)",
    "spawn": "start a viewer on 127.0.0.1 with a memory limit and stream to it (needs a "
    "display)",
}
"""One sentence per sink, for the command line's help."""
DEFAULT_VIEWER_PORT = 9876
REACHABILITY_TIMEOUT_S = 0.3
"""One TCP connect attempt; a refused loopback port answers at once."""
SPAWN_READY_TIMEOUT_S = 10.0

_TELEMETRY_URL = re.compile(r"^rerun(\+https?)?://[^\s/]+(/\S*)?$")
_MEMORY_LIMIT = re.compile(r"^[0-9]+(\.[0-9]+)?(%|B|[KMGT]i?B)$")


@dataclass(frozen=True)
class SinkSettings:
    """One telemetry sink (validated by the daemon configuration or the emulator's CLI).

    Attributes:
        kind: off, file, url or spawn.
        path: ``file``: the ``.rrd`` to write (parents are created).
        url: ``url``: the viewer's gRPC URL.
        memory_limit: ``spawn``: the viewer's memory limit (``1GB``, ``25%``).
        port: ``spawn``: the port the spawned viewer listens on (127.0.0.1).
    """

    kind: str = "off"
    path: Path | None = None
    url: str | None = None
    memory_limit: str = "1GB"
    port: int = DEFAULT_VIEWER_PORT

    def __post_init__(self) -> None:
        if self.kind not in SINKS:
            raise ValueError(f"telemetry sink {self.kind!r}: allowed {', '.join(SINKS)}")
        if self.kind == "file" and self.path is None:
            raise ValueError("telemetry sink file needs a path")
        if self.kind == "url" and not self.url:
            raise ValueError("telemetry sink url needs a URL")

    @classmethod
    def from_table(cls, values: Mapping[str, Any], prefix: str = "telemetry.",
                   source: str | None = None, directory: Path | None = None) -> SinkSettings:
        """Validate a ``[telemetry]`` table (``sink``, ``path``, ``url``, ``memory_limit``);
        relative paths are taken relative to ``directory`` (default: the working directory).
        Errors are :class:`~pneusus_hil.errors.ConfigError` naming ``prefix + key``."""
        helpers.reject_unknown_keys(values, ("sink", "path", "url", "memory_limit"), prefix,
                                    source)
        kind = helpers.choice(values.get("sink", "off"), f"{prefix}sink", SINKS, source)
        path = helpers.path_field(values, "path", prefix, source, directory or Path.cwd())
        if path is not None and path.suffix != ".rrd":
            raise ConfigError(f"{prefix}path", str(path), "a Rerun recording file ending in .rrd",
                              source)
        if kind == "file" and path is None:
            raise ConfigError(f"{prefix}path", values.get("path", ""),
                              'required when telemetry.sink = "file"', source)
        url = helpers.text(values["url"], f"{prefix}url", source) if "url" in values else ""
        if url and not _TELEMETRY_URL.match(url):
            raise ConfigError(f"{prefix}url", url,
                              "a Rerun gRPC URL such as rerun+http://127.0.0.1:9876/proxy", source)
        if kind == "url" and not url:
            raise ConfigError(f"{prefix}url", values.get("url", ""),
                              'required when telemetry.sink = "url"', source)
        memory_limit = helpers.text(values.get("memory_limit", "1GB"), f"{prefix}memory_limit",
                                    source)
        if not _MEMORY_LIMIT.match(memory_limit):
            raise ConfigError(f"{prefix}memory_limit", memory_limit,
                              "a size such as 512MB, 2GB or a share such as 25%", source)
        return cls(kind=kind, path=path, url=url or None, memory_limit=memory_limit)

    @property
    def enabled(self) -> bool:
        """Anything but ``off``."""
        return self.kind != "off"

    def describe(self) -> str:
        """A few words for reports: ``file out/x.rrd``, ``url rerun+http://...``."""
        if self.kind == "file":
            return f"file {self.path}"
        if self.kind == "url":
            return f"url {self.url}"
        if self.kind == "spawn":
            return f"spawned viewer on 127.0.0.1:{self.port} ({self.memory_limit})"
        return "off"


def viewer_address(url: str) -> tuple[str, int]:
    """Host and TCP port of a Rerun gRPC URL (``rerun+http://127.0.0.1:9876/proxy``)."""
    parts = urlsplit(url)
    if not parts.scheme.startswith("rerun") or not parts.hostname:
        raise ValueError(f"not a Rerun gRPC URL: {url!r}")
    default_port = 443 if parts.scheme == "rerun+https" else DEFAULT_VIEWER_PORT
    return parts.hostname, parts.port or default_port


def viewer_url(host: str, port: int) -> str:
    """The gRPC URL of a viewer at ``host:port``."""
    return f"rerun+http://{host}:{port}/proxy"


def unreachable_reason(host: str, port: int, timeout_s: float = REACHABILITY_TIMEOUT_S) -> str:
    """``""`` if a TCP connection to ``host:port`` opens within ``timeout_s``, else why not."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return ""
    except TimeoutError:
        return f"no answer within {timeout_s:g} s"
    except OSError as error:
        return error.strerror or type(error).__name__


def display_missing_reason() -> str:
    """``""`` if a viewer window can open (a display on Linux), else why not."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return ""


def viewer_executable() -> Path:
    """The ``rerun`` command of the installed rerun-sdk (a script beside this Python)."""
    return Path(sys.executable).parent / "rerun"


def viewer_binary() -> Path:
    """The viewer binary itself (``rerun_cli/rerun``): the ``rerun`` script runs it as a child
    and does not pass signals on, so a process to be stopped later must be the binary."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        binary = Path(spec.origin).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
        if binary.exists():
            return binary
    return viewer_executable()


def spawn_viewer(memory_limit: str, port: int = DEFAULT_VIEWER_PORT,
                 ready_timeout_s: float = SPAWN_READY_TIMEOUT_S) -> tuple[str, str]:
    """Start a viewer on 127.0.0.1:``port`` with ``memory_limit``; return (url, failure reason).

    The viewer is detached (its own session) and outlives the run. Fails with a reason, never
    raises: without a display, without the executable, or when it does not listen in time.
    """
    url = viewer_url("127.0.0.1", port)
    reason = display_missing_reason()
    if reason:
        return url, reason
    if not unreachable_reason("127.0.0.1", port):
        return url, ""  # a viewer already listens there: use it
    executable = viewer_binary()
    if not executable.exists():
        return url, f"no viewer executable at {executable}"
    try:
        viewer = subprocess.Popen(
            [str(executable), "--bind", "127.0.0.1", "--port", str(port),
             "--memory-limit", memory_limit],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True, env={**os.environ, "RERUN_APP_ONLY": "true"},
        )
    except OSError as error:
        return url, f"cannot start the viewer: {error.strerror or error}"
    deadline = time.monotonic() + ready_timeout_s
    while time.monotonic() < deadline:
        if viewer.poll() is not None:
            return url, f"the viewer exited at start (exit code {viewer.returncode})"
        if not unreachable_reason("127.0.0.1", port):
            return url, ""
        time.sleep(0.1)
    return url, f"the viewer did not listen on port {port} within {ready_timeout_s:g} s"
