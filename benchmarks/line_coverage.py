"""Line coverage of one module by one test file, with the standard library only (``trace``).

    .venv/bin/python benchmarks/line_coverage.py pneusus_hil/daemon/safety_gate.py \\
        tests/daemon/test_safety_gate.py

Runs pytest on the test file under :class:`trace.Trace` and prints which executable lines in
the module's function and method bodies never ran (module-level lines run at import, before
tracing starts, and are not judged). Exit code 0 when none is missing, 1 otherwise.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import sys
import trace
import types
from pathlib import Path

import pytest


def _code_lines(code: types.CodeType) -> set[int]:
    lines = {line for _, _, line in code.co_lines() if line}
    for constant in code.co_consts:
        if isinstance(constant, types.CodeType):
            lines |= _code_lines(constant)
    return lines


def _body_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for statement in node.body:
                lines |= {sub.lineno for sub in ast.walk(statement) if hasattr(sub, "lineno")}
    return lines


def main() -> int:
    """Print the missing lines; return 0 if there are none."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("module", help="path of the module, e.g. pneusus_hil/daemon/safety_gate.py")
    parser.add_argument("tests", help="the test file to run")
    arguments = parser.parse_args()
    path = Path(arguments.module).resolve()
    importlib.import_module(".".join(Path(arguments.module).with_suffix("").parts))
    tracer = trace.Trace(count=1, trace=0)
    status = tracer.runfunc(pytest.main, ["-q", "-p", "no:cacheprovider", arguments.tests])
    hit = {line for (file, line) in tracer.results().counts if Path(file).resolve() == path}
    source = path.read_text()
    judged = _code_lines(compile(source, str(path), "exec")) & _body_lines(ast.parse(source))
    missing = sorted(judged - hit)
    print(f"{arguments.module}: {len(judged) - len(missing)} of {len(judged)} body lines ran "
          f"under {arguments.tests} (pytest exit {status}); missing: {missing or 'none'}")
    return 0 if not missing and status == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
