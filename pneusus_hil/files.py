"""Output files: checked before any work is done, written atomically.

Every command that writes results checks its output directory first
(:func:`check_output_directory`): the path must not be under ``/proc`` or ``/sys`` (kernel
file systems), must not be a file or lie under one, and the directory is created and a probe
file with one byte is written and removed in it, so a directory that cannot be created, is not
writable or sits on a full disk is a one-line :class:`~pneusus_hil.errors.ConfigError` naming
the option and the path before a single step is simulated. :func:`check_output_file` does the
same for one file a process will write later (the daemon's candump log).

Writing is atomic (nothing is ever half written):

* :func:`atomic_file` yields a temporary path in the target's directory; when the block ends
  normally the file is renamed onto the target (``os.replace``: the same file system, so the
  target is either the old file or the complete new one), otherwise it is deleted;
* :func:`staged_directory` does this for a whole set of files written by code that takes a
  directory (figures, reports, the emulator's results): they are written into a hidden
  directory inside the output directory and moved into place one by one only after the last
  one was written; a failure deletes the staging directory, so the run leaves none of its files
  and every earlier file in the directory is untouched;
* :func:`writing_outputs` turns an ``OSError`` while writing (a full disk: ``ENOSPC``) into one
  ConfigError line naming the option and the path (exit code 2 on the command line).
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from pneusus_hil.errors import ConfigError

#: Kernel file systems: nothing is ever written below these.
VIRTUAL_FILE_SYSTEMS: tuple[Path, ...] = (Path("/proc"), Path("/sys"))

_PROBE_PREFIX = ".pneusus-probe-"
_STAGING_PREFIX = ".pneusus-staging-"
_TEMPORARY_PREFIX = ".pneusus-tmp-"


def check_output_directory(field: str, path: str | Path, source: str | None = None) -> Path:
    """Create the output directory ``path`` (with its parents) and prove that a file can be
    written in it; return it. Raises a one-line ConfigError naming ``field`` (the option, e.g.
    ``--out``), the path and why not."""
    directory = Path(path)
    text = str(path)
    if not text or "\x00" in text:
        raise ConfigError(field, text, "a directory path (not empty, no NUL characters)", source)
    _refuse_virtual(field, directory, source)
    if directory.exists() and not directory.is_dir():
        raise ConfigError(field, text, "exists and is not a directory", source)
    _refuse_under_file(field, directory, source)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(field, text, f"cannot create the directory ({_reason(error)})",
                          source) from None
    _probe(field, directory, text, "it", source)
    return directory


def check_output_file(field: str, path: str | Path, source: str | None = None) -> Path:
    """Check that the file ``path`` can be written later: it is not a directory and its
    directory is created and proven writable (as in :func:`check_output_directory`). The file
    itself is neither created nor changed."""
    file_path = Path(path)
    text = str(path)
    if not text or "\x00" in text:
        raise ConfigError(field, text, "a file path (not empty, no NUL characters)", source)
    _refuse_virtual(field, file_path, source)
    if file_path.is_dir():
        raise ConfigError(field, text, "is a directory, not a file", source)
    _refuse_under_file(field, file_path, source)
    try:
        file_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(field, text, f"cannot create its directory ({_reason(error)})",
                          source) from None
    _probe(field, file_path.parent, text, "its directory", source)
    return file_path


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` when the block ends
    normally, delete it when the block raises (the exception propagates)."""
    target = Path(path)
    descriptor, name = tempfile.mkstemp(dir=target.parent,
                                        prefix=f"{_TEMPORARY_PREFIX}{target.name}.")
    os.close(descriptor)
    temporary = Path(name)
    try:
        yield temporary
        os.chmod(temporary, _file_mode())
        os.replace(temporary, target)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_text_atomically(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_file`; return the path."""
    target = Path(path)
    with atomic_file(target) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return target


@contextlib.contextmanager
def staged_directory(out_dir: str | Path) -> Iterator[Path]:
    """Yield a new hidden directory inside ``out_dir`` (created) to write a set of files into;
    when the block ends normally every file in it is moved to the same place under ``out_dir``
    (each by ``os.replace``), otherwise the directory and everything in it is deleted."""
    target = Path(out_dir)
    target.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=target, prefix=_STAGING_PREFIX))
    try:
        yield staging
        for file in sorted(p for p in staging.rglob("*") if not p.is_dir()):
            destination = target / file.relative_to(staging)
            destination.parent.mkdir(parents=True, exist_ok=True)
            os.replace(file, destination)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def final_paths(paths: list[Path], staging: Path, out_dir: Path) -> list[Path]:
    """Where the files ``paths`` written into ``staging`` are after the move to ``out_dir``."""
    return [out_dir / path.relative_to(staging) for path in paths]


@contextlib.contextmanager
def writing_outputs(field: str, path: str | Path) -> Iterator[None]:
    """Turn an ``OSError`` raised in the block (a full disk, a removed directory) into one
    ConfigError line naming ``field`` and ``path``."""
    try:
        yield
    except OSError as error:
        raise output_error(field, path, error) from None


def output_error(field: str, path: str | Path, error: OSError) -> ConfigError:
    """The one-line error for ``error`` while writing the outputs of ``field`` = ``path``."""
    where = f" ({error.filename})" if error.filename else ""
    return ConfigError(field, str(path), f"writing the outputs failed ({_reason(error)}{where}); "
                       "no file is left half written")


def _refuse_virtual(field: str, path: Path, source: str | None) -> None:
    resolved = path.resolve()
    for root in VIRTUAL_FILE_SYSTEMS:
        if resolved == root or root in resolved.parents:
            raise ConfigError(field, str(path), f"is under {root}, a kernel file system; "
                              "choose a directory on a disk", source)


def _refuse_under_file(field: str, path: Path, source: str | None) -> None:
    """Raise when the nearest existing ancestor of ``path`` is not a directory."""
    for ancestor in path.absolute().parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise ConfigError(field, str(path),
                                  f"is under {ancestor}, which is a file, not a directory",
                                  source)
            return


def _probe(field: str, directory: Path, text: str, where: str, source: str | None) -> None:
    """Create, write one byte to and remove a probe file in ``directory`` (``where`` names it
    in the message: "it", "its directory")."""
    try:
        descriptor, name = tempfile.mkstemp(dir=directory, prefix=_PROBE_PREFIX)
    except OSError as error:
        raise ConfigError(field, text, f"cannot create a file in {where} ({_reason(error)})",
                          source) from None
    try:
        os.write(descriptor, b"\n")
    except OSError as error:
        raise ConfigError(field, text, f"cannot write a file in {where} ({_reason(error)})",
                          source) from None
    finally:
        os.close(descriptor)
        with contextlib.suppress(OSError):
            os.unlink(name)


def _reason(error: OSError) -> str:
    """``ENOSPC: No space left on device``."""
    code = errno.errorcode.get(error.errno or 0)
    text = error.strerror or str(error)
    return f"{code}: {text}" if code else text


def _file_mode() -> int:
    """0666 minus the umask: what ``open()`` would have given the file (``mkstemp`` gives
    0600). The umask is read from ``/proc/self/status``; setting and restoring it (the
    fallback) is not safe while other threads create files, so it is done only without
    ``/proc``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask
