"""The fault table of the README: daemon reaction, recovery and funnel per fault kind.

Runs the back-to-back bench (:mod:`pneusus_hil.faults.bench`: emulator core and daemon core in
one process, simulated time) on the paper scenario, proposed controller, 500 Hz: one fault per
run in [3.0, 3.5) s of a 6 s run, against the fault-free run; then bisects the largest iid
sensor-frame drop probability (drops from t = 0 to the end of the 10 s scenario) at which e1
stays inside the funnel for every seed.

    .venv/bin/python benchmarks/fault_table.py                 # table and drop rate, ~1 min
    .venv/bin/python benchmarks/fault_table.py --no-drop-rate  # the table only, ~25 s

Prints Markdown and writes JSON (``--out``). A measurement, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.faults.bench import BenchSettings
from pneusus_hil.faults.reactions import (
    default_cases,
    largest_holding_drop_rate,
    measure_all,
    reaction_table,
)


def main() -> int:
    """Print the fault table (and the drop-rate bisection); return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="proposed")
    parser.add_argument("--rate-hz", type=float, default=500.0)
    parser.add_argument("--hold-missing-periods", type=int, default=2)
    parser.add_argument("--funnel-loss-periods", type=int, default=5)
    parser.add_argument("--seeds", type=int, default=3, help="seeds per drop probability")
    parser.add_argument("--no-drop-rate", action="store_true", help="skip the bisection")
    parser.add_argument("--no-table", action="store_true", help="skip the fault table")
    parser.add_argument("--out", default="out/fault-table.json")
    arguments = parser.parse_args()
    settings = BenchSettings(core=CoreSettings(
        controller=arguments.controller, rate_hz=arguments.rate_hz,
        hold_missing_periods=arguments.hold_missing_periods,
        funnel_loss_periods=arguments.funnel_loss_periods,
    ))
    started = time.perf_counter()
    result: dict[str, object] = {
        "settings": {key: value for key, value in vars(arguments).items() if key != "out"},
    }
    if not arguments.no_table:
        _, reactions = measure_all(
            default_cases(), settings=settings,
            progress=lambda name: print(f"  {name}", file=sys.stderr, flush=True),
        )
        print(f"Paper scenario, {arguments.controller}, {arguments.rate_hz:g} Hz; each fault "
              "in [3.0, 3.5) s of a 6 s run (states: A ACTIVE, F SAFE, S STANDBY).\n")
        print(reaction_table(reactions))
        result["reactions"] = [dataclasses.asdict(item) for item in reactions]
    if not arguments.no_drop_rate:
        drops = largest_holding_drop_rate(settings=settings,
                                          seeds=tuple(range(1, arguments.seeds + 1)))
        print(f"\nlargest iid drop probability with e1 inside the funnel for seeds "
              f"1..{arguments.seeds} (10 s, drops from t = 0): {drops.rate:.4f} "
              f"(fails at {drops.failing_rate:.4f})")
        for probability, seed, held, margin_m in drops.trials:
            print(f"  p = {probability:.4f} seed {seed}: {'holds' if held else 'fails'}, "
                  f"min margin {margin_m * 1000:+.2f} mm")
        result["drop_rate"] = dataclasses.asdict(drops)
    print(f"\nwall time {time.perf_counter() - started:.1f} s", file=sys.stderr)
    out = Path(arguments.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
