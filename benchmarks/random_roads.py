"""Write a suite of random roads drawn off every shipped suite: the check for conditions that no
suite names.

Each case draws one road kind (ISO 8608 class A-E, a cosine bump or pothole, a change of road
level, a table-top hump or trench, a sine), its size, speed and start, a load (constant,
stepped or oscillating) and a duration from the ranges below, all from one seed, so a file is
reproducible from its header. The physical corner gets the loads it can carry at its supply
pressure (450-680 kg), the paper plant 400-800 kg. Every case starts at the static equilibrium,
or with ``--moving-start`` away from it: the body +-5 cm from its rest height and moving at
+-0.3 m/s, the bellow +-0.5 bar from its static pressure (drawn from a second generator of the
same seed, so the roads are those of the file without it).

    .venv/bin/python benchmarks/random_roads.py --seed 172 --cases 30 --plant physical \\
        --out scenarios/suite-random-physical.toml
    .venv/bin/pneusus-hil suite --suite scenarios/suite-random-physical.toml --sensor-path \\
        --rate-hz 100,250,2000 --jobs 2
    .venv/bin/python benchmarks/daemon_roads.py scenarios/suite-random-physical.toml \\
        --controllers passive,proposed_road,lqr,skyhook --rate-hz 500 --jobs 2

A generator, not a test: nothing here asserts a number.
"""

from __future__ import annotations

import argparse
import random
import sys
from pathlib import Path

MASS_RANGE_KG = {"paper": (400.0, 800.0), "physical": (450.0, 680.0)}
ROAD_KINDS = ("sine", "bump", "pothole", "step", "hump", "iso", "iso")
"""Drawn with equal weight: ISO roads twice as often as each other kind."""
AT_REST = ("{ body_height_m = 0.0, body_velocity_m_s = 0.0, wheel_height_m = 0.0, "
           "wheel_velocity_m_s = 0.0, bellow_pressure_pa = 0.0 }")


def _mass(rng: random.Random, low_kg: float, high_kg: float) -> str:
    mass_kg = rng.uniform(low_kg, high_kg)
    kind = rng.choice(("constant", "constant", "sine", "step"))
    if kind == "constant":
        return f'{{ kind = "constant", value_kg = {mass_kg:.0f} }}'
    if kind == "sine":
        return (f'{{ kind = "sine", mean_kg = {mass_kg:.0f}, amplitude_kg = '
                f'{rng.uniform(20.0, 90.0):.0f}, angular_frequency_rad_s = '
                f'{rng.uniform(0.3, 6.0):.2f} }}')
    final_kg = min(high_kg, max(low_kg, mass_kg + rng.uniform(-120.0, 120.0)))
    return (f'{{ kind = "step", initial_kg = {mass_kg:.0f}, final_kg = {final_kg:.0f}, '
            f'step_time_s = {rng.uniform(1.0, 4.0):.2f} }}')


def _road(rng: random.Random, kind: str, speed: float) -> str:
    if kind == "sine":
        return (f'{{ kind = "sine", amplitude_m = {rng.uniform(0.002, 0.04):.4f}, '
                f'frequency_hz = {10.0 ** rng.uniform(-0.7, 1.2):.3f} }}')
    if kind in ("bump", "pothole"):
        height = rng.uniform(0.01, 0.09) * (1.0 if kind == "bump" else -1.0)
        return (f'{{ kind = "bump", amplitude_m = {height:.4f}, length_m = '
                f'{rng.uniform(0.5, 12.0):.2f}, speed_m_s = {speed:.2f}, '
                f'start_time_s = {rng.uniform(0.5, 2.0):.2f} }}')
    if kind == "step":
        return (f'{{ kind = "step", amplitude_m = {rng.uniform(-0.06, 0.06):.4f}, '
                f'ramp_length_m = {rng.uniform(0.3, 5.0):.2f}, speed_m_s = {speed:.2f}, '
                f'start_time_s = {rng.uniform(0.5, 2.0):.2f} }}')
    if kind == "hump":
        return (f'{{ kind = "step", amplitude_m = {rng.uniform(-0.08, 0.08):.4f}, '
                f'ramp_length_m = {rng.uniform(0.3, 3.0):.2f}, speed_m_s = {speed:.2f}, '
                f'start_time_s = {rng.uniform(0.5, 2.0):.2f}, '
                f'plateau_length_m = {rng.uniform(0.5, 8.0):.2f} }}')
    return (f'{{ kind = "iso8608", road_class = "{rng.choice("ABCDE")}", speed_m_s = '
            f'{speed:.2f}, seed = {rng.randint(100, 10000)} }}')


def _moving_start(rng: random.Random) -> str:
    return (f"{{ body_height_m = {rng.uniform(-0.05, 0.05):.4f}, body_velocity_m_s = "
            f"{rng.uniform(-0.3, 0.3):.3f}, wheel_height_m = 0.0, wheel_velocity_m_s = 0.0, "
            f"bellow_pressure_pa = {rng.uniform(-0.5e5, 0.5e5):.0f} }}")


def random_suite(seed: int, cases: int, plant: str, moving_start: bool = False) -> str:
    """The suite file's text: ``cases`` random roads on ``plant`` from ``seed``; with
    ``moving_start`` each starts away from rest."""
    rng = random.Random(seed)
    start_rng = random.Random(seed * 7 + 1)
    low_kg, high_kg = MASS_RANGE_KG[plant]
    option = " --moving-start" if moving_start else ""
    kind_of_start = "moving-" if moving_start else ""
    lines = [
        "# Random roads off every shipped suite, written by",
        f"#   .venv/bin/python benchmarks/random_roads.py --seed {seed} --cases {cases} "
        f"--plant {plant}{option}",
        "# (the module doc of that script says what is drawn and how to run it).",
        f'name = "random-{kind_of_start}{plant}-{seed}"',
        f'plant = "{plant}"',
        "",
    ]
    for index in range(cases):
        kind = rng.choice(ROAD_KINDS)
        mass = _mass(rng, low_kg, high_kg)
        road = _road(rng, kind, rng.uniform(3.0, 35.0))  # the speed is drawn for every kind
        lines += [
            "[[case]]",
            f'name = "r{index:02d}-{kind}"',
            f'group = "{kind}"',
            f"road = {road}",
            f"mass = {mass}",
            f"initial_state = {_moving_start(start_rng) if moving_start else AT_REST}",
            f"duration_s = {rng.uniform(5.0, 9.0):.1f}",
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=172, help="random seed (default: 172)")
    parser.add_argument("--cases", type=int, default=30, help="number of roads (default: 30)")
    parser.add_argument("--plant", choices=sorted(MASS_RANGE_KG), default="physical",
                        help="the plant of every case (default: physical)")
    parser.add_argument("--out", type=Path, default=None,
                        help="suite file to write (default: standard output)")
    parser.add_argument("--moving-start", action="store_true",
                        help="start every case away from rest (body +-5 cm, +-0.3 m/s; "
                             "bellow +-0.5 bar)")
    args = parser.parse_args(argv)
    if not 1 <= args.cases <= 10_000:
        parser.error(f"--cases = {args.cases}: allowed 1..10000")
    text = random_suite(args.seed, args.cases, args.plant, args.moving_start)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    from pneusus_hil.files import write_text_atomically  # only for a file: stdout stays light
    from pneusus_hil.suite.definition import load_suite

    write_text_atomically(args.out, text)
    load_suite(args.out)  # every case checked as a suite reads it
    print(f"wrote {args.cases} roads to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
