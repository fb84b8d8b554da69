"""Bumpless engagement and controller switching, before and after, on the back-to-back bench.

Two measurements on the paper scenario at 500 Hz (simulated time; :mod:`pneusus_hil.faults`):

* ``forced``: the daemon is forced SAFE (``fail_safe``) at a phase of the run and re-engages
  after its 10 good periods (22 ms at 0 V); per controller and phase, the e1 swing after the
  re-engagement (max |e1 - e1(t_e)| over 0.5 s, e1 against the scenario's x_d; beside it the
  same against the x_d the controller in charge reports, its own tracking error, which moves
  with a road-following reference), the deviation from the fault-free run, the
  deviation from the *informed* counterfactual (the same periods at 0 V through a valve fault
  the daemon does not see, the controller kept running: what the restart itself adds), the
  first command's step from the applied voltage and the largest applied step.
* ``switches``: the run starts with controller A; at ``--switch-s`` an authenticated request
  selects B; per pair, the swing after the switch, the first step and the largest applied step.
* ``fault-free``: no fault and no switch; per controller the same swing measures over 0.5 s
  windows starting at each ``--phases`` time: what the plant and the law do by themselves, the
  yardstick for the two above (a road-following law's own tracking error moves with the road).

Each with ``CoreSettings.bumpless_engagement`` False (the engagement of earlier versions: plain
reset, estimator restarted) and True. A measurement, not a test.

    .venv/bin/python benchmarks/bumpless.py forced [--controllers proposed,cfc] [--phases 0.8,1.0]
    .venv/bin/python benchmarks/bumpless.py switches [--switch-s 3.0]
    .venv/bin/python benchmarks/bumpless.py fault-free --phases 2,2.5,3,3.5,4,4.5,5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import ControllerSelection
from pneusus_hil.can.secoc import RequestSender, RequestVerifier, SecOcKey
from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.faults.bench import BenchRun, BenchSettings, run_back_to_back
from pneusus_hil.faults.reactions import informed_counterfactual, takeovers
from pneusus_hil.sim.scenario import paper_scenario

CONTROLLERS = ("proposed", "proposed_road", "cfc", "ppf", "backstepping", "skyhook", "lqr")
PHASES = (0.1, 0.2, 0.3, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0,
          1.05, 1.1, 1.2, 1.3, 1.5, 2.0, 3.0)
KEY = SecOcKey(bytes(range(16)))


def _window(run: BenchRun, other: BenchRun, start: int, rows: int) -> float:
    error = run.series["tracking_error_m"][start:start + rows]
    return float(np.max(np.abs(error - other.series["tracking_error_m"][start:start + rows])))


def forced(controllers: list[str], phases: list[float]) -> list[dict[str, object]]:
    """The forced SAFE scan (module docstring)."""
    rows = []
    for name in controllers:
        for bumpless in (False, True):
            core = CoreSettings(controller=name, bumpless_engagement=bumpless)
            base = BenchSettings(core=core)
            duration = max(phases) + 1.0
            reference = run_back_to_back(paper_scenario(), base, duration_s=duration)
            for phase in phases:
                settings = dataclasses.replace(base, forced_safe_s=(phase,))
                run = run_back_to_back(paper_scenario(), settings, duration_s=phase + 1.0)
                found = [item for item in takeovers(run) if item.kind == "re-engagement"]
                if not found:
                    continue
                item = found[0]
                informed = informed_counterfactual(run, settings, duration_s=phase + 1.0)
                row = {
                    "controller": name, "bumpless": bumpless, "phase_s": phase,
                    "swing_mm": item.swing_m * 1e3, "own_swing_mm": item.own_swing_m * 1e3,
                    "deviation_mm": _window(run, reference, item.index, item.window_rows) * 1e3,
                    "vs_informed_mm": _window(run, informed, item.index, item.window_rows) * 1e3,
                    "first_step_v": item.first_step_v, "max_step_v": item.max_step_v,
                }
                rows.append(row)
                print(f"  {name:14s} {'bumpless' if bumpless else 'old     '} {phase:4.2f} s: "
                      f"swing {row['swing_mm']:6.2f} (own x_d {row['own_swing_mm']:6.2f})  "
                      f"deviation {row['deviation_mm']:6.2f}  "
                      f"vs informed {row['vs_informed_mm']:6.2f} mm  first step "
                      f"{item.first_step_v:5.2f} V  max step {item.max_step_v:5.2f} V",
                      file=sys.stderr, flush=True)
    return rows


def switches(controllers: list[str], switch_s: float) -> list[dict[str, object]]:
    """Every ordered pair of ``controllers`` switched at ``switch_s`` (module docstring)."""
    codec = Codec.from_dbc()
    rows = []
    for bumpless in (False, True):
        for first in controllers:
            for second in controllers:
                if first == second:
                    continue
                sender = RequestSender(codec, KEY)
                message = sender.pack(True, ControllerSelection.from_config_name(second))
                core = CoreSettings(controller=first, bumpless_engagement=bumpless)
                run = run_back_to_back(paper_scenario(), BenchSettings(core=core),
                                       duration_s=switch_s + 1.0,
                                       verifier=RequestVerifier(codec, KEY),
                                       requests=[(switch_s, bytes(message.data))])
                found = [item for item in takeovers(run) if item.kind == "switch"]
                item = found[0]
                row = {"from": first, "to": second, "bumpless": bumpless,
                       "swing_mm": item.swing_m * 1e3, "own_swing_mm": item.own_swing_m * 1e3,
                       "first_step_v": item.first_step_v,
                       "max_step_v": item.max_step_v,
                       "states_after": sorted(set(run.series["daemon_state"][item.index:]
                                                  .astype(int).tolist()))}
                rows.append(row)
                print(f"  {'bumpless' if bumpless else 'old     '} {first:14s} -> {second:14s}: "
                      f"swing {row['swing_mm']:6.2f} mm (own x_d {row['own_swing_mm']:6.2f})  "
                      f"first step {item.first_step_v:5.2f} V  "
                      f"max step {item.max_step_v:5.2f} V  states {row['states_after']}",
                      file=sys.stderr, flush=True)
    return rows


def fault_free(controllers: list[str], phases: list[float]) -> list[dict[str, object]]:
    """The swing measures of a run without fault or switch (module docstring)."""
    rows = []
    for name in controllers:
        run = run_back_to_back(paper_scenario(), BenchSettings(core=CoreSettings(controller=name)),
                               duration_s=max(phases) + 1.0)
        series = run.series
        time_s = series["time_s"]
        window = round(0.5 / float(time_s[1] - time_s[0]))
        for phase in phases:
            k = int(np.searchsorted(time_s, phase))
            row: dict[str, object] = {"controller": name, "phase_s": phase, "bumpless": True}
            for key, column in (("swing_mm", "tracking_error_m"),
                                ("own_swing_mm", "own_tracking_error_m")):
                error = series[column][k:k + window]
                row[key] = float(np.max(np.abs(error - error[0]))) * 1e3
            rows.append(row)
            print(f"  {name:14s} {phase:4.2f} s: swing {row['swing_mm']:6.2f} "
                  f"(own x_d {row['own_swing_mm']:6.2f}) mm", file=sys.stderr, flush=True)
    return rows


def _summary(rows: list[dict[str, object]], key: str, group: str) -> None:
    for bumpless in (False, True):
        chosen = [row for row in rows if row["bumpless"] is bumpless]
        if not chosen:
            continue
        print(f"\n{'bumpless' if bumpless else 'old engagement'}: worst per {group}")
        for name in dict.fromkeys(str(row[group]) for row in chosen):
            mine = [row for row in chosen if str(row[group]) == name]
            worst = max(mine, key=lambda row: float(row[key]))  # type: ignore[arg-type]
            steps = [float(row["max_step_v"]) for row in mine  # type: ignore[arg-type]
                     if "max_step_v" in row]
            step = f", largest applied step {max(steps):.2f} V" if steps else ""
            print(f"  {name:14s} {key} {float(worst[key]):6.2f} (at "  # type: ignore[arg-type]
                  f"{worst.get('phase_s', worst.get('to'))}){step}")


def main() -> int:
    """Run the chosen measurement; print a summary, write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("measurement", choices=("forced", "switches", "fault-free"))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--phases", default=",".join(f"{p:g}" for p in PHASES))
    parser.add_argument("--switch-s", type=float, default=3.0)
    parser.add_argument("--out", default=None)
    arguments = parser.parse_args()
    controllers = arguments.controllers.split(",")
    started = time.perf_counter()
    if arguments.measurement == "forced":
        rows = forced(controllers, [float(p) for p in arguments.phases.split(",")])
        _summary(rows, "vs_informed_mm", "controller")
        _summary(rows, "swing_mm", "controller")
    elif arguments.measurement == "fault-free":
        rows = fault_free(controllers, [float(p) for p in arguments.phases.split(",")])
        _summary(rows, "own_swing_mm", "controller")
    else:
        rows = switches(controllers, arguments.switch_s)
        _summary(rows, "swing_mm", "from")
        _summary(rows, "own_swing_mm", "to")
    print(f"\nwall time {time.perf_counter() - started:.1f} s", file=sys.stderr)
    out = Path(arguments.out or f"out/bumpless-{arguments.measurement}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
