"""The daemon core's handling of one sensor frame, in-process and in lock-step (no bus).

Drives :class:`pneusus_hil.faults.bench.BackToBackBench` (the paper scenario) and times every
``DaemonCore.iterate`` that carries a sensor frame plus the packing of what it returns, as the
service does between ``recv`` and ``send``; with ``--parts`` also the monitor, estimator,
controller, state machine, gate and packer on their own; with ``--profile`` a cProfile.

    .venv/bin/python benchmarks/handling.py --controller proposed_road --rate-hz 500 --parts
    .venv/bin/python benchmarks/handling.py --idle-s 0.0018     # idle between frames

Back to back, every frame finds the caches and the CPU as the previous one left them. The daemon
in real time sleeps in ``recv`` for most of each period, and other processes run meanwhile;
``--idle-s`` sleeps that long before each sensor frame (outside the timed part), so the same
handling is measured as it starts after an idle gap.

A measurement, not a test: nothing here asserts a number. The first third is left out.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from pneusus_hil.can.codec import FramePacker
from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.faults.bench import BackToBackBench, BenchSettings
from pneusus_hil.sim.scenario import paper_scenario


def timed(samples: list[float], function: Callable[..., Any]) -> Callable[..., Any]:
    """``function`` that appends its wall time (s) to ``samples``."""
    def wrapper(*arguments: Any, **options: Any) -> Any:
        started = time.perf_counter()
        result = function(*arguments, **options)
        samples.append(time.perf_counter() - started)
        return result
    return wrapper


class _Forwarding:
    """``target`` with one attribute replaced (a compiled object's methods cannot be)."""

    def __init__(self, target: Any, attribute: str, replacement: Any) -> None:
        self._target, self._attribute, self._replacement = target, attribute, replacement

    def __getattr__(self, name: str) -> Any:
        return self._replacement if name == self._attribute else getattr(self._target, name)


def main() -> int:
    """Run the bench once and print p50/p99 in us."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="proposed_road")
    parser.add_argument("--rate-hz", type=float, default=500.0)
    parser.add_argument("--duration-s", type=float, default=6.0)
    parser.add_argument("--parts", action="store_true")
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--idle-s", type=float, default=0.0,
                        help="sleep this long (s) before each sensor frame, outside the timing")
    arguments = parser.parse_args()
    bench = BackToBackBench(paper_scenario(), BenchSettings(core=CoreSettings(
        controller=arguments.controller, rate_hz=arguments.rate_hz)),
        duration_s=arguments.duration_s)
    core, packer = bench.core, FramePacker(bench.codec)
    samples: dict[str, list[float]] = {"handling": []}
    iterate = core.iterate
    idle_s = arguments.idle_s

    def handling(t_s: float, message: Any = None) -> Any:
        if message is None:
            return iterate(t_s)
        if idle_s > 0.0:
            time.sleep(idle_s)
        started = time.perf_counter()
        out = iterate(t_s, message)
        for frame in out:
            packer.pack(frame, t_s)
        samples["handling"].append(time.perf_counter() - started)
        return out

    core.iterate = handling  # type: ignore[method-assign]
    if arguments.parts:
        for name, part, attribute in (
                ("monitor", "monitor", "on_frame"), ("estimator", "estimator", "update"),
                ("static pressure", "static_pressure", "update"),
                ("stuck readings", "stuck_readings", "update"),
                ("controller", "controller", "step"), ("state machine", "state_machine", "step"),
                ("gate", "gate", "step"), ("packer", None, "pack")):
            samples[name] = []
            owner = packer if part is None else getattr(core, part)
            wrapped = timed(samples[name], getattr(owner, attribute))
            try:
                setattr(owner, attribute, wrapped)
            except AttributeError:  # a compiled (native) object: time it through a proxy
                assert part is not None
                setattr(core, part, _Forwarding(owner, attribute, wrapped))
    profile = cProfile.Profile() if arguments.profile else None
    if profile is not None:
        profile.enable()
    bench.run()
    if profile is not None:
        profile.disable()
        pstats.Stats(profile).sort_stats("tottime").print_stats(30)
    load = ", ".join(f"{value:.2f}" for value in os.getloadavg())
    print(f"{arguments.controller}, {arguments.rate_hz:g} Hz, idle {idle_s * 1e3:g} ms before "
          f"each frame, load average {load}")
    for name, values in samples.items():
        microseconds = np.asarray(values[len(values) // 3:]) * 1e6
        print(f"{name:14s} p50 {np.percentile(microseconds, 50):7.1f} us  "
              f"p99 {np.percentile(microseconds, 99):7.1f} us  ({len(values)} calls)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
