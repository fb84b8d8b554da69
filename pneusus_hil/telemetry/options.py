"""Telemetry options of ``pneusus-emulator`` (the daemon takes the same from ``[telemetry]``).

Validation is :meth:`SinkSettings.from_table`, the daemon configuration's own, so both
processes accept exactly the same sinks, paths, URLs and memory limits; an error names the
option.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pneusus_hil.errors import ConfigError
from pneusus_hil.telemetry.sink import SINKS, SinkSettings
from pneusus_hil.telemetry.stream import checked_recording_id, new_recording_id

_OPTION_OF_FIELD = {
    "telemetry.sink": "--telemetry",
    "telemetry.path": "--telemetry-path",
    "telemetry.url": "--telemetry-url",
    "telemetry.memory_limit": "--telemetry-memory-limit",
}


def add_telemetry_options(parser: argparse.ArgumentParser) -> None:
    """--telemetry, --telemetry-path, --telemetry-url, --telemetry-memory-limit,
    --recording-id, --telemetry-blueprint."""
    add = parser.add_argument
    add("--telemetry", default="off",
        help=f"telemetry sink: {', '.join(SINKS)}, see below (default: off)")
    add("--telemetry-path", default=None,
        help="--telemetry file: the .rrd to write (default: none, required with file)")
    add("--telemetry-url", default=None,
        help="--telemetry url: the viewer, e.g. rerun+http://127.0.0.1:9876/proxy "
        "(default: none, required with url)")
    add("--telemetry-memory-limit", default="1GB",
        help="--telemetry spawn: memory limit of the viewer (default: 1GB)")
    add("--recording-id", default=None,
        help="Rerun recording id shared with the daemon (default: a new one)")
    add("--telemetry-blueprint", action="store_true",
        help="send the viewer layout (when no daemon of the recording sends it)")


def telemetry_from_options(arguments: argparse.Namespace) -> tuple[SinkSettings, str, bool]:
    """The sink, the recording id and whether to send the blueprint; ConfigError if invalid."""
    table: dict[str, str] = {"sink": arguments.telemetry,
                             "memory_limit": arguments.telemetry_memory_limit}
    if arguments.telemetry_path is not None:
        table["path"] = arguments.telemetry_path
    if arguments.telemetry_url is not None:
        table["url"] = arguments.telemetry_url
    try:
        sink = SinkSettings.from_table(table, directory=Path.cwd())
    except ConfigError as error:
        option = _OPTION_OF_FIELD.get(error.field, error.field)
        raise ConfigError(option, error.value, error.allowed) from None
    recording_id = (new_recording_id() if arguments.recording_id is None
                    else checked_recording_id("--recording-id", arguments.recording_id))
    return sink, recording_id, bool(arguments.telemetry_blueprint)
