"""Compile the offline loop's hot modules with mypyc (pneusus_hil/native.py says which and why).

    .venv/bin/python scripts/build_native.py            # rebuild if any source changed
    .venv/bin/python scripts/build_native.py --force    # rebuild anyway
    .venv/bin/python scripts/build_native.py --remove   # back to pure Python

Without mypy (the ``dev`` extra) or a C compiler it says so and exits 0: everything then runs from
source, only slower. The extension modules go beside their sources (ignored by git), mypyc's
shared library into the environment's site-packages, the source digests into
``pneusus_hil/native-build.json``; a source edited afterwards makes :mod:`pneusus_hil.native`
run every module from source until this is run again (``scripts/setup.sh`` and
``scripts/test.sh`` do).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
# This process only hashes and builds: it runs nothing compiled, and says nothing about a stale
# build (which is what it is here to replace). Its probe of the result runs without this.
_OWN_ENVIRONMENT = dict(os.environ)
os.environ["PNEUSUS_HIL_PURE_PYTHON"] = "1"

from plant_emulator import compiled_periods  # noqa: E402  (needs ROOT on the path)
from pneusus_hil import native  # noqa: E402

LIBRARY_GLOB = "*__mypyc.*"
"""mypyc's shared library of all compiled modules (``<hash>__mypyc.<suffix>``)."""


def say(message: str) -> None:
    print(f"native: {message}", file=sys.stderr, flush=True)


def missing_tool() -> str | None:
    """Why mypyc cannot build here (None: it can)."""
    if importlib.util.find_spec("mypyc") is None:
        return "mypy (mypyc) is not installed (pip install -e '.[dev]')"
    compiler = shlex.split(sysconfig.get_config_var("CC") or "cc")[:1]
    if not compiler or shutil.which(compiler[0]) is None:
        return f"no C compiler ({' '.join(compiler) or 'CC'} not found)"
    if not Path(sysconfig.get_paths()["include"], "Python.h").exists():
        return "no Python headers (Python.h)"
    return None


def site_packages() -> Path:
    return Path(sysconfig.get_paths()["platlib"])


def remove_build() -> None:
    """Delete the extension modules (those of the recorded build too, which may have compiled
    other modules), the recorded shared library and the build record."""
    manifest = native.manifest_path()
    try:
        record = json.loads(manifest.read_text(encoding="utf-8"))
        library, recorded = str(record.get("library", "")), list(record.get("modules", {}))
    except (OSError, ValueError, AttributeError):
        library, recorded = "", []
    generated = compiled_periods.GENERATED_MODULE
    for path in native.built_extensions(
            [*dict.fromkeys([*recorded, *native.COMPILED_MODULES, generated])]):
        path.unlink()
    native.source_path(generated).unlink(missing_ok=True)
    if library:
        for path in site_packages().glob(f"{library}.*"):
            path.unlink()
    manifest.unlink(missing_ok=True)


def compile_modules() -> None:
    generated = compiled_periods.GENERATED_MODULE
    native.source_path(generated).write_text(compiled_periods.module_source(), encoding="utf-8")
    modules = (*native.COMPILED_MODULES, generated)
    digests = {module: native.source_digest(module) for module in modules}
    sources = [str(native.source_path(module).relative_to(ROOT)) for module in modules]
    say(f"compiling {len(sources)} modules with mypyc (about a minute)")
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="pneusus-native-") as scratch:
        # mypyc builds in place relative to its working directory: a scratch directory whose
        # packages are links to ours puts the extension modules beside our sources, and keeps
        # the build tree and setuptools' reading of a pyproject.toml out of the checkout.
        for package in {module.split(".")[0] for module in native.COMPILED_MODULES}:
            Path(scratch, package).symlink_to(ROOT / package, target_is_directory=True)
        completed = subprocess.run(
            [sys.executable, "-m", "mypyc", "--config-file", str(ROOT / "pyproject.toml"),
             *sources], cwd=scratch, capture_output=True, text=True, check=False)
        if completed.returncode != 0:
            sys.stderr.write(completed.stdout[-4000:] + completed.stderr[-4000:])
            raise SystemExit("native: mypyc failed (above); the modules run from source")
        libraries = sorted(Path(scratch).glob(LIBRARY_GLOB))
        if len(libraries) != 1:
            raise SystemExit(f"native: expected one mypyc shared library, found "
                             f"{[path.name for path in libraries]}")
        library = libraries[0]
        target = site_packages() / library.name
        target.unlink(missing_ok=True)
        shutil.move(str(library), target)
    name = library.name.split(".")[0]
    native.manifest_path().write_text(json.dumps(
        {"modules": digests, "generated": [generated], "library": name,
         "mypy": _mypy_version(),
         "python": sys.version.split()[0]}, indent=1) + "\n", encoding="utf-8")
    say(f"compiled in {time.monotonic() - started:.0f} s ({name} in {target.parent})")


def _mypy_version() -> str:
    from mypy.version import __version__

    return __version__


def check_loaded() -> str:
    """What a fresh interpreter reports (compiled modules in use, or why not)."""
    probe = ("import pneusus_hil.native as n, pneusus_hil.control.proposed as p; "
             "print(n.status(), p.__file__)")
    environment = {key: value for key, value in _OWN_ENVIRONMENT.items()
                   if key != native.PURE_PYTHON_VARIABLE}
    completed = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                               check=False, cwd=ROOT.parent, env=environment)
    return (completed.stdout.strip() or completed.stderr.strip()).splitlines()[-1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    parser.add_argument("--remove", action="store_true",
                        help="delete the compiled modules (everything runs from source)")
    arguments = parser.parse_args()
    if arguments.remove:
        remove_build()
        say("removed; every module runs from source")
        return 0
    reason = native.stale_reason()
    generated = native.source_path(compiled_periods.GENERATED_MODULE)
    if reason is None and (not generated.exists() or generated.read_text(encoding="utf-8")
                           != compiled_periods.module_source()):
        reason = "the plant equations changed since their periods were compiled"
    if reason is None and not arguments.force:
        say("the compiled modules are up to date")
        return 0
    missing = missing_tool()
    if missing is not None:
        say(f"not compiling: {missing}; the modules run from source (slower)")
        return 0
    if reason is not None:
        say(f"rebuilding: {reason}")
    remove_build()
    compile_modules()
    loaded = check_loaded()
    if not loaded.startswith("compiled"):
        raise SystemExit(f"native: built, but a fresh interpreter reports: {loaded}")
    say("in use: " + loaded)
    return 0


if __name__ == "__main__":
    sys.exit(main())
