"""Numbers of the physical plant (plant_emulator.physical): operating points, modes, cost, RK4 step.

    .venv/bin/python benchmarks/physical_plant.py        # about 30 s

Prints Markdown: the static operating point per load, small-signal stiffness and passive modes
against the paper plant, valve flows, microseconds per scalar ``derivative`` call, and the RK4
step study (fixed step h, command held over 20 ms slots so every h sees the same input;
error = largest height difference from an h = 0.05 ms reference, "diverged" when a state is
non-finite or beyond 1 m). A measurement, not a test: nothing is asserted.
"""

from __future__ import annotations

import math
import time

import numpy as np

from plant_emulator.integrator import rk4_hold
from plant_emulator.parameters import PlantParameters
from plant_emulator.physical import PhysicalQuarterCar
from plant_emulator.physical_parameters import PhysicalParameters
from plant_emulator.pneumatics import anr_volume_flow_l_min, nominal_flow_l_min
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import BumpRoad, FlatRoad, Iso8608Road


def modes(jacobian: np.ndarray) -> list[tuple[float, float]]:
    """(frequency Hz, damping ratio) of the oscillatory modes, slowest first."""
    values = [e for e in np.linalg.eigvals(jacobian) if e.imag > 1e-6]
    return [(abs(e) / (2 * math.pi), -e.real / abs(e)) for e in sorted(values, key=abs)]


def numeric_jacobian(car: PhysicalQuarterCar, state: tuple[float, ...]) -> np.ndarray:
    columns = []
    for index in range(len(state)):
        step = 1e-7 * max(1.0, abs(state[index]))
        plus = list(state)
        minus = list(state)
        plus[index] += step
        minus[index] -= step
        columns.append((np.array(car.derivative(0.0, plus, 0.0))
                        - np.array(car.derivative(0.0, minus, 0.0))) / (2 * step))
    return np.array(columns).T


def operating_points() -> None:
    print("| load kg | P abs bar | P gauge bar | air mass g | bellow k N/m | total k N/m "
          "| body mode Hz / zeta | wheel hop Hz / zeta | fill kg/s | exhaust kg/s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for mass_kg in (450.0, 550.0, 650.0, 700.0):
        car = PhysicalQuarterCar(PhysicalParameters(), FlatRoad(), ConstantMass(mass_kg))
        p = car.parameters
        state = car.static_state(mass_kg)
        pressure_pa = car.pressure_pa(state)
        bellow_k = p.polytropic_index * pressure_pa * car.ride_area_m2**2 / car.ride_volume_m3
        (body_hz, body_zeta), (hop_hz, hop_zeta) = modes(numeric_jacobian(car, state)[:4, :4])
        fill = car.valve_mass_flow_kg_s((*state[:5], 1.0, state[6]))
        exhaust = -car.valve_mass_flow_kg_s((*state[:5], -1.0, state[6]))
        print(f"| {mass_kg:.0f} | {pressure_pa / 1e5:.3f} | "
              f"{(pressure_pa - p.atmospheric_pressure_pa) / 1e5:.3f} | {state[4] * 1e3:.3f} | "
              f"{bellow_k:.0f} | {bellow_k + p.suspension_stiffness_n_m:.0f} | "
              f"{body_hz:.3f} / {body_zeta:.3f} | {hop_hz:.2f} / {hop_zeta:.3f} | "
              f"{fill:.4f} | {exhaust:.4f} |")
    car = PhysicalQuarterCar(PhysicalParameters(), FlatRoad(), ConstantMass(550.0))
    rest = car.static_state(550.0)
    fill = car.valve_mass_flow_kg_s((*rest[:5], 1.0, rest[6]))
    print(f"\nFill flow at 550 kg = {anr_volume_flow_l_min(fill):.0f} l/min ANR; ISO nominal "
          f"flow of the valve (6 bar gauge, 1 bar drop) = {nominal_flow_l_min(car.orifice):.0f} "
          "l/min.")
    paper = PlantParameters()
    m, mu = 550.0, paper.unsprung_mass_kg
    k = paper.suspension_stiffness_n_m + paper.pneumatic_stiffness_n_m
    c, kt, ct = paper.suspension_damping_n_s_m, paper.tire_stiffness_n_m, paper.tire_damping_n_s_m
    a = np.array([[0, 1, 0, 0], [-k / m, -c / m, k / m, c / m], [0, 0, 0, 1],
                  [k / mu, c / mu, -(k + kt) / mu, -(c + ct) / mu]])
    (body_hz, body_zeta), (hop_hz, hop_zeta) = modes(a)
    print(f"Paper plant at rest (P_as = 0, k_s + k_a = {k:.0f} N/m): body {body_hz:.3f} Hz / "
          f"zeta {body_zeta:.3f}, wheel hop {hop_hz:.2f} Hz / zeta {hop_zeta:.3f}.\n")


def cost() -> None:
    car = PhysicalQuarterCar(PhysicalParameters(), Iso8608Road(duration_s=2.0), ConstantMass(550))
    state = car.static_state(550.0)
    calls = 20000
    best = math.inf
    for _ in range(5):
        start = time.perf_counter()
        for index in range(calls):
            car.derivative(index * 1e-4, state, 3.0)
        best = min(best, (time.perf_counter() - start) / calls)
    print(f"Scalar derivative: {best * 1e6:.1f} us per call (ISO 8608 road, best of 5).\n")


def run(car, voltage, duration_s, step_s):
    state = car.static_state(550.0)
    heights = []
    sample_every = round(0.02 / step_s)
    for index in range(round(duration_s / step_s)):
        t_s = index * step_s
        if index % sample_every == 0:
            heights.append((state[0], state[2]))
        state = rk4_hold(car.derivative, t_s, state, voltage(t_s), step_s, 1)
        if not all(math.isfinite(v) for v in state) or abs(state[0]) > 1 or abs(state[2]) > 1:
            return None
    return np.array(heights)


def step_study() -> None:
    generator = np.random.default_rng(3)
    slots = generator.choice([-10.0, -4.0, 0.0, 4.0, 10.0], size=200)

    def chatter(t_s: float) -> float:
        return float(slots[int(t_s / 0.02 + 1e-9) % slots.size])

    cases = {
        "stuck -10 V onto the stop (4 s)": (FlatRoad(), lambda t: -10.0, 4.0),
        "stuck +10 V onto the rebound stop (4 s)": (FlatRoad(), lambda t: 10.0, 4.0),
        "8 cm x 1 m bump at 15 m/s, lift-off (1.5 s)": (
            BumpRoad(0.08, 1.0, 15.0, 0.1), lambda t: 0.0, 1.5),
        "12 cm x 1.5 m bump at 20 m/s, 23 mm into the stop (1.5 s)": (
            BumpRoad(0.12, 1.5, 20.0, 0.1), lambda t: 0.0, 1.5),
        "ISO C 20 m/s, random +-10 V per 20 ms (4 s)": (
            Iso8608Road("C", 20.0, 4.0, seed=1), chatter, 4.0),
    }
    steps_ms = (0.25, 0.5, 1.0, 2.0, 4.0, 5.0, 10.0, 20.0)
    print("| case | " + " | ".join(f"h = {h:g} ms" for h in steps_ms) + " |")
    print("|---|" + "---|" * len(steps_ms))
    for name, (road, voltage, duration_s) in cases.items():
        car = PhysicalQuarterCar(PhysicalParameters(), road, ConstantMass(550.0))
        reference = run(car, voltage, duration_s, 5e-5)
        cells = []
        for h_ms in steps_ms:
            result = run(car, voltage, duration_s, h_ms * 1e-3)
            if result is None:
                cells.append("diverged")
            else:
                cells.append(f"{np.max(np.abs(result - reference)) * 1e3:.3g} mm")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    operating_points()
    cost()
    step_study()
