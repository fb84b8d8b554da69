"""``pneusus-hil examples``: the files shipped with pneusus-hil, listed or copied out.

An installed pneusus-hil has no checkout: the DBC, the example scenarios and the deploy files
(systemd units, CAN set-up scripts, example configurations) come with the package. ``examples``
lists them; ``examples NAME... --out DIR`` copies them (``all`` for every file); ``examples
NAME`` alone prints one to standard output.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from pneusus_hil.cli.options import check_output_directory
from pneusus_hil.data import data_path
from pneusus_hil.errors import ConfigError
from pneusus_hil.files import atomic_file, writing_outputs

_GROUPS = ("pneusus.dbc", "scenarios", "deploy")


def shipped_files() -> dict[str, Path]:
    """Every shipped file by its name relative to the data folder (``deploy/config/ecu.toml``)."""
    files: dict[str, Path] = {}
    for group in _GROUPS:
        root = data_path(group)
        if root.is_file():
            files[group] = root
            continue
        for path in sorted(root.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                files[path.relative_to(data_path()).as_posix()] = path
    return files


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``examples`` parser."""
    parser = subparsers.add_parser(
        "examples",
        help="list or copy the shipped DBC, example scenarios and deploy files",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help="shipped files to copy or print, e.g. scenarios/example.toml, "
                        "deploy/config/ecu.toml, pneusus.dbc, or all (default: list them)")
    parser.add_argument("--out", default=None,
                        help="directory to copy them into, keeping their relative paths "
                        "(default: print one file to standard output)")
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """List, print or copy shipped files; returns the exit code."""
    files = shipped_files()
    if not arguments.names:
        for name in files:
            print(name)
        return 0
    names = list(files) if arguments.names == ["all"] else arguments.names
    for name in names:
        if name not in files:
            raise ConfigError("NAME", name, "a shipped file (see: pneusus-hil examples) or all")
    if arguments.out is None:
        if len(names) != 1:
            raise ConfigError("--out", None, "required to copy more than one file")
        sys.stdout.write(files[names[0]].read_text())
        return 0
    out_dir = check_output_directory("--out", arguments.out)
    with writing_outputs("--out", out_dir):
        for name in names:
            target = out_dir / name
            target.parent.mkdir(parents=True, exist_ok=True)
            with atomic_file(target) as temporary:
                shutil.copyfile(files[name], temporary)
            print(target)
    return 0
