"""How well the daemon's static-pressure reference works on the physical corner (simulated time).

For each road and time constant: the physical corner under LQR (or ``--controller``) at 500 Hz
with true heights and velocities, the pressure given to the controller as the deviation from
:class:`pneusus_hil.estimation.static_pressure.StaticPressureEstimator` fed with the corner's
sensor readings (lag and noise), and the mass unknown to the controller. Prints the RMS error of
that deviation against the true one (after the first 0.5 s), the Wk RMS of the run and of the
same run with the true deviation, and for the load steps the time after the step until the
error stays within 10 % and 1 % of the step's static-pressure change.

    .venv/bin/python benchmarks/static_pressure.py [--time-constants 0.025,0.05,0.1] \\
        [--fast-time-constant 0]

A measurement, not a test (the tests are ``tests/estimation/test_static_pressure.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.measurement import EstimatedPressureMeasurement, NominalMassFullState
from pneusus_hil.sim.scenario import daemon_static_pressure, scenario_from_mapping

RATE_HZ = 500.0
_START = {"bellow_pressure_pa": 0.0}
CASES: dict[str, dict] = {
    "ISO B 20 m/s": {"base": "iso8608-c", "initial_state": _START,
                     "road": {"kind": "iso8608", "road_class": "B", "speed_m_s": 20.0}},
    "ISO D 30 m/s": {"base": "iso8608-c", "initial_state": _START,
                     "road": {"kind": "iso8608", "road_class": "D", "speed_m_s": 30.0}},
    "bump 5 cm x 5 m 10 m/s": {"base": "bump", "initial_state": _START,
                               "road": {"kind": "bump", "amplitude_m": 0.05, "length_m": 5.0,
                                        "speed_m_s": 10.0}},
    "bump 8 cm x 2 m 20 m/s": {"base": "bump", "initial_state": _START,
                               "road": {"kind": "bump", "amplitude_m": 0.08, "length_m": 2.0,
                                        "speed_m_s": 20.0}},
    "550 -> 700 kg at 1 s, flat": {"base": "bump", "duration_s": 5.0, "initial_state": _START,
                                   "road": {"kind": "flat"},
                                   "mass": {"kind": "step", "initial_kg": 550.0,
                                            "final_kg": 700.0, "step_time_s": 1.0}},
    "700 -> 450 kg at 1 s, flat": {"base": "bump", "duration_s": 5.0, "initial_state": _START,
                                   "road": {"kind": "flat"},
                                   "mass": {"kind": "step", "initial_kg": 700.0,
                                            "final_kg": 450.0, "step_time_s": 1.0}},
    "paper (550 + 100 sin(pi t) kg)": {"base": "paper"},
}


def settling_s(errors: np.ndarray, step_pa: float, share: float, step_index: int) -> float:
    """Time after the step until |error| stays within ``share`` of the step (s)."""
    outside = np.flatnonzero(np.abs(errors[step_index:]) > share * abs(step_pa))
    return (outside[-1] + 1) / RATE_HZ if outside.size else 0.0


def main() -> int:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-constants", default="0.025,0.05,0.1")
    parser.add_argument("--controller", default="lqr")
    parser.add_argument("--fast-time-constant", type=float, default=None,
                        help="fast_time_constant_s of the estimate (default: the settings' "
                             "default; 0: the slow balance alone)")
    arguments = parser.parse_args()
    fast = ({} if arguments.fast_time_constant is None
            else {"fast_time_constant_s": arguments.fast_time_constant})
    taus = [float(text) for text in arguments.time_constants.split(",")]
    print(f"{arguments.controller}, {RATE_HZ:g} Hz, physical corner with its sensor model")
    print("| case | Wk true deviation | " + " | ".join(
        f"tau {tau:g} s: RMS error kPa, Wk, settle 10 % / 1 % s" for tau in taus) + " |")
    print("|---|---:|" + "---:|" * len(taus))
    for name, spec in CASES.items():
        scenario = scenario_from_mapping({**spec, "plant": {"model": "physical"}}, None, name)
        settings = kpi_settings_for(scenario)
        truth = run_closed_loop(scenario, make_controller(arguments.controller,
                                                          scenario.controller, RATE_HZ),
                                RATE_HZ, NominalMassFullState())
        cells = [f"{compute_kpis(truth.series, settings)['rms_acceleration_iso_wk_m_s2']:.4f}"]
        for tau in taus:
            path = EstimatedPressureMeasurement(
                dataclasses.replace(daemon_static_pressure(scenario), time_constant_s=tau,
                                    **fast),
                1.0 / RATE_HZ)
            run = run_closed_loop(scenario, make_controller(arguments.controller,
                                                            scenario.controller, RATE_HZ),
                                  RATE_HZ, path)
            errors = np.array(path.errors_pa)
            wk = compute_kpis(run.series, settings, run.divergence_time_s)[
                "rms_acceleration_iso_wk_m_s2"]
            cell = f"{np.sqrt(np.mean(errors[round(0.5 * RATE_HZ):] ** 2)) / 1e3:.2f}, {wk:.4f}"
            if "kg at 1 s" in name:
                step_index = round(1.0 * RATE_HZ)
                mass = scenario.mass
                step_pa = (mass.mass_kg(2.0) - mass.mass_kg(0.0)) * 9.80665 / 0.0047
                cell += (f", {settling_s(errors, step_pa, 0.1, step_index):.3f} / "
                         f"{settling_s(errors, step_pa, 0.01, step_index):.3f}")
            if run.divergence_time_s is not None:
                cell += f" (diverged {run.divergence_time_s:.2f} s)"
            cells.append(cell)
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
