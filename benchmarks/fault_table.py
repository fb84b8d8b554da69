"""The fault table of the README: daemon reaction, recovery and funnel per fault kind.

Runs the back-to-back bench (:mod:`pneusus_hil.faults.bench`: emulator core and daemon core in
one process, simulated time) on the paper scenario, proposed controller, 500 Hz: one fault per
run in [3.0, 3.5) s of a 6 s run, against the fault-free run; then bisects the largest iid
sensor-frame drop probability (drops from t = 0 to the end of the 10 s scenario) at which e1
stays inside the funnel for every seed.

    .venv/bin/python benchmarks/fault_table.py                 # table and drop rate, ~1 min
    .venv/bin/python benchmarks/fault_table.py --no-drop-rate  # the table only, ~25 s
    .venv/bin/python benchmarks/fault_table.py --no-drop-rate --no-bumpless   # the old engagement
    .venv/bin/python benchmarks/fault_table.py --no-drop-rate --bound         # + physical bound

The table's last two columns are the takeover measures of :mod:`pneusus_hil.faults.reactions`
(the largest e1 swing after a re-engagement, the largest applied command step around it).
``--bound`` adds, per row with a re-engagement, the swing of a counterfactual in which the valve
goes to its bound against the measured body velocity at the re-engagement and stays there until
the velocity reverses: the swing no controller can avoid with this valve. ``--no-bumpless``
measures the engagement of earlier versions (plain reset, estimator restarted every time).

Prints Markdown and writes JSON (``--out``). A measurement, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from pneusus_hil.control.base import Controller, ControlOutput, Measurement
from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.faults.bench import BackToBackBench, BenchSettings
from pneusus_hil.faults.reactions import (
    FaultCase,
    default_cases,
    largest_holding_drop_rate,
    measure_all,
    reaction_table,
    takeovers,
)
from pneusus_hil.sim.scenario import paper_scenario


class FullAuthority:
    """Wraps a controller: from its second start on (a re-engagement) it commands the valve's
    bound against the measured body velocity until that velocity changes sign, then lets the
    controller act again. Everything else is the wrapped controller's."""

    def __init__(self, inner: Controller, bound_v: float) -> None:
        self.inner = inner
        self.bound_v = bound_v
        self.starts = 0
        self.sign: float | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(self, *arguments: Any, **options: Any) -> None:
        self.starts += 1
        self.sign = None
        self.inner.reset(*arguments, **options)

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        output = self.inner.step(t_s, measurement)
        if self.starts < 2:
            return output
        velocity = measurement.body_velocity_m_s
        if self.sign is None:
            self.sign = -math.copysign(1.0, velocity)
        if velocity * self.sign < 0.0:
            return output._replace(valve_voltage_v=self.sign * self.bound_v)
        self.starts = 1  # reversed: from now on the controller
        return output


def bound_swing_m(case: FaultCase, settings: BenchSettings) -> float | None:
    """The counterfactual swing of ``--bound`` for ``case`` (None: no re-engagement)."""
    scenario = dataclasses.replace(paper_scenario(), faults=(case.spec,))
    bench = BackToBackBench(scenario, settings, duration_s=6.0)
    wrapped = FullAuthority(bench.core.controller,
                            settings.core.controller_parameters.saturation_bound_v)
    bench.core.controller = wrapped  # type: ignore[assignment]
    bench.core.controllers[bench.core.selection] = wrapped  # type: ignore[assignment]
    found = [item for item in takeovers(bench.run()) if item.kind == "re-engagement"]
    return max(item.swing_m for item in found) if found else None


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
    parser.add_argument("--no-bumpless", action="store_true",
                        help="the engagement of earlier versions (plain reset)")
    parser.add_argument("--bound", action="store_true",
                        help="add the full-authority swing per re-engagement row")
    parser.add_argument("--out", default="out/fault-table.json")
    arguments = parser.parse_args()
    settings = BenchSettings(core=CoreSettings(
        controller=arguments.controller, rate_hz=arguments.rate_hz,
        hold_missing_periods=arguments.hold_missing_periods,
        funnel_loss_periods=arguments.funnel_loss_periods,
        bumpless_engagement=not arguments.no_bumpless,
    ))
    started = time.perf_counter()
    result: dict[str, object] = {
        "settings": {key: value for key, value in vars(arguments).items() if key != "out"},
    }
    if not arguments.no_table:
        cases = default_cases()
        _, reactions = measure_all(
            cases, settings=settings,
            progress=lambda name: print(f"  {name}", file=sys.stderr, flush=True),
        )
        engagement = "old engagement (plain reset)" if arguments.no_bumpless else "bumpless"
        print(f"Paper scenario, {arguments.controller}, {arguments.rate_hz:g} Hz, {engagement}; "
              "each fault in [3.0, 3.5) s of a 6 s run (states: A ACTIVE, F SAFE, S STANDBY).\n")
        print(reaction_table(reactions))
        result["reactions"] = [dataclasses.asdict(item) for item in reactions]
        if arguments.bound:
            print("\nfull-authority bound (valve at its limit against the body velocity from "
                  "the re-engagement until it reverses):")
            bounds = {}
            for case, item in zip(cases, reactions, strict=True):
                if item.reengagement_swing_m is None:
                    continue
                bound = bound_swing_m(case, settings)
                bounds[case.name] = bound
                print(f"  {case.name}: swing {item.reengagement_swing_m * 1000:.2f} mm, "
                      f"bound {'-' if bound is None else f'{bound * 1000:.2f}'} mm")
            result["bounds_m"] = bounds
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
