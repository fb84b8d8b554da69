"""What the daemon does under each fault, how long recovery takes, and the largest drop rate.

Measured on the back-to-back bench (:mod:`pneusus_hil.faults.bench`), in simulated time, one
fault per run against a fault-free reference run of the same scenario. Definitions (document
of record for the fault table):

* **left ACTIVE after**: time from the fault start to the first period not in ACTIVE;
* **out of ACTIVE**: total time not in ACTIVE from the fault start to the end of the run;
* **recovery**: time from the fault end until the daemon is ACTIVE and the true tracking error
  e1 = x1 - x_d is inside the funnel (-kappa_l rho(t), kappa_u rho(t)), both for the rest of
  the run; 0 when that never stopped or held again before the fault ended, ``None`` when it is
  not so at the end of the run;
* **back on track**: time from the fault end until |e1 - e1_ref| <= ``track_tolerance_m``
  (0.3 mm, a tenth of rho_inf) for the rest of the run, e1_ref from the fault-free run;
* **funnel held**: e1 strictly inside the funnel at every sample of the whole run.

The funnel is judged on plant time, from the start of the run; after a SAFE episode the daemon
restarts its controller bumplessly (its funnel continues its plan around the present error),
the plant-time funnel knows nothing of that.

Takeovers (:func:`takeovers`; a controller starts on a moving plant: a re-engagement after a
SAFE or STANDBY episode, or a switch at run time), each over a window of ``window_s`` (0.5 s)
or until the daemon leaves ACTIVE or the next takeover:

* **e1 swing**: the largest |e1(t) - e1(t_e)| in the window, e1 at the takeover t_e as the
  origin: how far the body moves from where the controller took it over;
* **command step**: the largest |u_k - u_k-1| of the voltages applied in the window, the one
  before the takeover included (the gate's rate limit bounds it); the step the controller's
  *first* command asks for from the voltage applied before it (``requested_voltage_v``), the
  bump of the takeover itself: above the gate's rate-limit step the gate had to cut it and the
  controller's view of its command was not the applied one; and the largest such step in the
  window, which also holds the law's own saturated switching (the fault-free proposed
  controller asks for more than 10 V in 0.12 % of its periods, :mod:`pneusus_hil.daemon.
  safety_gate`);
* against a counterfactual (:func:`informed_counterfactual`, forced SAFE only): the same run
  with the valve held at 0 V over the same periods by a valve fault the daemon does not see,
  so its controller kept running, informed; max |e1 - e1_informed| in the window is the part
  of the deviation the restart itself causes, the rest is what the periods at 0 V cost.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from plant_emulator.faults import FaultSpec
from pneusus_hil.can.frames import ControllerSelection, DaemonState
from pneusus_hil.faults.bench import BenchRun, BenchSettings, run_back_to_back
from pneusus_hil.sim.scenario import Scenario, paper_scenario

TRACK_TOLERANCE_M = 0.0003
TAKEOVER_WINDOW_S = 0.5
"""Window after a takeover over which its swing and command steps are measured, s."""


@dataclass(frozen=True)
class Takeover:
    """A controller starting on a moving plant, measured over its window (SI)."""

    kind: str
    """``re-engagement`` (ACTIVE again after another state) or ``switch`` (the controller
    changed while ACTIVE)."""
    index: int
    """The first row (period) of the new controller."""
    time_s: float
    controller: str
    error_m: float
    """e1 at the takeover."""
    swing_m: float
    """max |e1(t) - e1(t_e)| over the window, e1 against the scenario's x_d."""
    max_step_v: float
    """Largest change between consecutive applied voltages, the one before included."""
    first_step_v: float
    """|first command of the controller - the voltage applied before it|."""
    max_requested_step_v: float
    """Largest step of the controller's command from the previously applied voltage."""
    window_rows: int
    """Rows in the window."""
    own_swing_m: float = float("nan")
    """The same with e1 against the x_d of the controller in charge (its own tracking error:
    a road-following reference moves with the road)."""


def takeovers(run: BenchRun, window_s: float = TAKEOVER_WINDOW_S) -> list[Takeover]:
    """Every re-engagement after the first engagement and every switch of ``run``."""
    series = run.series
    states = series["daemon_state"].astype(int)
    codes = series["controller"].astype(int)
    active = states == int(DaemonState.ACTIVE)
    time_s = series["time_s"]
    period_s = float(time_s[1] - time_s[0])
    starts: list[tuple[str, int]] = []
    for k in range(1, len(states)):
        if active[k] and not active[k - 1]:
            starts.append(("re-engagement", k))
        elif active[k] and active[k - 1] and codes[k] != codes[k - 1]:
            starts.append(("switch", k))
    result = []
    window = max(1, round(window_s / period_s))
    applied = series["valve_voltage_v"]
    requested = series["requested_voltage_v"]
    error = series["tracking_error_m"]
    own = series.get("own_tracking_error_m", error)
    for number, (kind, k) in enumerate(starts):
        end = min(len(states), k + window)
        if number + 1 < len(starts):
            end = min(end, starts[number + 1][1])
        leaving = np.flatnonzero(~active[k:end])
        if leaving.size:
            end = k + int(leaving[0])
        rows = slice(k, end)
        asked = requested[rows] - applied[k - 1:end - 1]
        result.append(Takeover(
            kind=kind, index=k, time_s=float(time_s[k]),
            controller=ControllerSelection(int(codes[k])).config_name,
            error_m=float(error[k]),
            swing_m=float(np.max(np.abs(error[rows] - error[k]))),
            max_step_v=float(np.max(np.abs(np.diff(applied[k - 1:end])))),
            first_step_v=float(abs(requested[k] - applied[k - 1])),
            max_requested_step_v=float(np.nanmax(np.abs(asked))) if np.any(
                np.isfinite(asked)) else 0.0,
            window_rows=end - k,
            own_swing_m=float(np.max(np.abs(own[rows] - own[k]))),
        ))
    return result


def informed_counterfactual(run: BenchRun, settings: BenchSettings | None = None,
                            duration_s: float | None = None) -> BenchRun:
    """``run`` (forced SAFE episodes, no bus faults) again, the daemon never leaving ACTIVE:
    the valve is held at 0 V over exactly the periods ``run`` was not ACTIVE after its first
    engagement, by a valve fault the daemon cannot see."""
    states = run.series["daemon_state"].astype(int)
    time_s = run.series["time_s"]
    period_s = float(time_s[1] - time_s[0])
    away = np.flatnonzero(states != int(DaemonState.ACTIVE))
    faults = []
    start = None
    for position, k in enumerate(away):
        if k == 0:
            continue
        if start is None:
            start = int(k)
        if position + 1 == len(away) or away[position + 1] != k + 1:
            faults.append(FaultSpec("valve_stuck", start * period_s - 1e-9,
                                    (int(k) + 1) * period_s - 1e-9, None, {"voltage_v": 0.0}))
            start = None
    base = settings if settings is not None else BenchSettings()
    informed = dataclasses.replace(base, forced_safe_s=())
    scenario = dataclasses.replace(run.scenario, faults=tuple(faults))
    return run_back_to_back(scenario, informed, duration_s=duration_s)


@dataclass(frozen=True)
class FaultCase:
    """A named fault for the table."""

    name: str
    spec: FaultSpec


def default_cases(start_s: float = 3.0, end_s: float = 3.5) -> tuple[FaultCase, ...]:
    """One case per fault kind (two for drops and babbling), all in ``[start_s, end_s)``."""

    def case(name: str, kind: str, channel: str | None = None, **parameters: float) -> FaultCase:
        return FaultCase(name, FaultSpec(kind, start_s, end_s, channel, parameters))

    return (
        case("drop 10 % (single frames)", "drop", probability=0.1),
        case("drop bursts of 5 (p 0.02)", "drop", probability=0.02, burst_frames=5),
        case("sensor outage (drop 100 %)", "drop", probability=1.0),
        case("delay 1 ms + jitter 0..2 ms", "delay", delay_s=0.001, jitter_s=0.002),
        case("stuck body height", "stuck_sensor", "body_height_m"),
        case("stuck bellow pressure", "stuck_sensor", "bellow_pressure_pa"),
        case("body height offset +2 mm", "offset", "body_height_m", offset=0.002),
        case("body height gain 1.2", "gain", "body_height_m", gain=1.2),
        case("body height noise 0.5 mm rms", "noise", "body_height_m", std=0.0005),
        case("body height step 1 mm", "quantisation", "body_height_m", step=0.001),
        case("CRC corrupted (p 0.2)", "crc_corruption", probability=0.2),
        case("counter frozen", "counter_freeze"),
        case("counter skips 1 per frame", "counter_skip", skip=1),
        case("wrong length (7 bytes)", "wrong_length", length_bytes=7),
        case("wrong Data ID (ValveCommand's)", "wrong_data_id"),
        case("babbling node 2 kHz, random ids", "babbling", rate_hz=2000.0),
        case("babbling on the sensor id 2 kHz", "babbling", rate_hz=2000.0,
             arbitration_id=0x100),
        case("valve stuck closed (0 V)", "valve_stuck", voltage_v=0.0),
        case("valve stuck at its last command", "valve_stuck"),
        case("valve flow 50 %", "valve_reduced_flow", flow_factor=0.5),
        case("supply pressure lost", "supply_pressure_loss"),
    )


@dataclass(frozen=True)
class FaultReaction:
    """The measured reaction to one fault (times in s, see the module docstring)."""

    name: str
    kind: str
    start_s: float
    end_s: float
    states: str
    """The daemon states from the fault start on, repeats collapsed (A = ACTIVE, ...)."""
    left_active_after_s: float | None
    out_of_active_s: float
    safe_entries: int
    recovery_s: float | None
    back_on_track_s: float | None
    funnel_held: bool
    min_margin_m: float
    peak_deviation_m: float
    """Largest |e1 - e1_ref| from the fault start on."""
    counts: dict[str, int]
    takeovers: tuple[Takeover, ...] = ()
    """The re-engagements of the run (:func:`takeovers`)."""

    @property
    def reengagement_swing_m(self) -> float | None:
        """The largest e1 swing after a re-engagement (None: the daemon never left ACTIVE)."""
        swings = [item.swing_m for item in self.takeovers if item.kind == "re-engagement"]
        return max(swings) if swings else None

    @property
    def max_command_step_v(self) -> float | None:
        """The largest applied command step around a re-engagement (None: none)."""
        steps = [item.max_step_v for item in self.takeovers if item.kind == "re-engagement"]
        return max(steps) if steps else None

    @property
    def detection(self) -> str:
        """The counts that moved, as ``kind n`` items (empty: the daemon did not notice)."""
        return ", ".join(f"{name} {value}" for name, value in self.counts.items() if value)


_STATE_LETTERS = {DaemonState.INIT: "I", DaemonState.STANDBY: "S", DaemonState.ACTIVE: "A",
                  DaemonState.SAFE: "F"}


def measure_reaction(case: FaultCase, reference: BenchRun, settings: BenchSettings | None = None,
                     duration_s: float | None = None) -> FaultReaction:
    """Run ``case`` on the reference run's scenario and compare it with ``reference``."""
    scenario = dataclasses.replace(reference.scenario, faults=(case.spec,))
    run = run_back_to_back(scenario, settings, duration_s=duration_s)
    return reaction_of(case, run, reference)


def reaction_of(case: FaultCase, run: BenchRun, reference: BenchRun,
                track_tolerance_m: float = TRACK_TOLERANCE_M) -> FaultReaction:
    """The reaction metrics of ``run`` (with ``case``) against the fault-free ``reference``."""
    spec = case.spec
    series = run.series
    time_s = series["time_s"]
    states = series["daemon_state"].astype(int)
    error = series["tracking_error_m"]
    inside = (error < series["funnel_upper_m"]) & (error > series["funnel_lower_m"])
    active = states == int(DaemonState.ACTIVE)
    after = time_s >= spec.start_s - 1e-12
    period_s = float(time_s[1] - time_s[0])
    reference_error = reference.series["tracking_error_m"]
    rows = min(len(error), len(reference_error))
    deviation = np.abs(error[:rows] - reference_error[:rows])
    not_active = np.flatnonzero(after & ~active)
    counts = run.core.monitor.counts()
    return FaultReaction(
        name=case.name,
        kind=spec.kind,
        start_s=spec.start_s,
        end_s=spec.end_s,
        states=_state_path(states[after]),
        left_active_after_s=(float(time_s[not_active[0]] - spec.start_s)
                             if not_active.size else None),
        out_of_active_s=float(not_active.size * period_s),
        safe_entries=run.core.state_machine.safe_entries,
        recovery_s=_recovery_s(time_s, after & ~(active & inside), spec.end_s),
        back_on_track_s=_recovery_s(time_s[:rows], after[:rows] & (deviation > track_tolerance_m),
                                    spec.end_s),
        funnel_held=run.funnel_held,
        min_margin_m=float(run.kpis["ppf_min_margin_m"]),
        peak_deviation_m=float(np.max(deviation[after[:rows]])) if np.any(after[:rows]) else 0.0,
        counts={
            "crc": counts.crc, "length": counts.length, "repeated": counts.repeated,
            "sequence": counts.sequence, "lost": counts.lost_frames, "timeout": counts.timeout,
            "range": counts.out_of_range, "unknown id": counts.unknown_id,
            "held": run.core.counters.held_periods,
            "funnel lost": run.core.counters.funnel_losses,
            "sensor at limit": run.core.counters.range_periods,
            "stuck reading": run.core.counters.stuck_reading_periods,
        },
        takeovers=tuple(takeovers(run)),
    )


def _state_path(states: np.ndarray) -> str:
    letters = [_STATE_LETTERS[DaemonState(int(state))] for state in states]
    path = [letter for index, letter in enumerate(letters)
            if index == 0 or letter != letters[index - 1]]
    text = "".join(path)
    return text if len(text) <= 12 else f"{text[:5]}..({len(path)})..{text[-3:]}"


def _recovery_s(time_s: np.ndarray, bad: np.ndarray, end_s: float) -> float | None:
    indices = np.flatnonzero(bad)
    if indices.size == 0:
        return 0.0
    last = int(indices[-1])
    if last == time_s.size - 1 or not math.isfinite(end_s):
        return None
    return max(0.0, float(time_s[last + 1]) - end_s)


def measure_all(cases: Iterable[FaultCase], scenario: Scenario | None = None,
                settings: BenchSettings | None = None, duration_s: float | None = 6.0,
                progress: Callable[[str], None] | None = None,
                ) -> tuple[BenchRun, list[FaultReaction]]:
    """The fault-free reference run and the reaction to every case."""
    scenario = scenario if scenario is not None else paper_scenario()
    reference = run_back_to_back(dataclasses.replace(scenario, faults=()), settings,
                                 duration_s=duration_s)
    reactions = []
    for case in cases:
        if progress is not None:
            progress(case.name)
        reactions.append(measure_reaction(case, reference, settings, duration_s))
    return reference, reactions


def _ms(value: float | None) -> str:
    return "not recovered" if value is None else f"{value * 1000:.0f} ms"


def reaction_table(reactions: Sequence[FaultReaction]) -> str:
    """The Markdown fault table (times in ms)."""
    lines = [
        "| fault | daemon states | left ACTIVE after | out of ACTIVE | detected as | recovery "
        "| back on track | e1 in funnel | min margin mm | e1 swing after re-engagement mm "
        "| max step V |",
        "|---|---|---:|---:|---|---:|---:|:---:|---:|---:|---:|",
    ]
    for item in reactions:
        left = "-" if item.left_active_after_s is None else _ms(item.left_active_after_s)
        swing = item.reengagement_swing_m
        step = item.max_command_step_v
        lines.append(
            f"| {item.name} | {item.states} | {left} | {_ms(item.out_of_active_s)} | "
            f"{item.detection or 'not noticed'} | {_ms(item.recovery_s)} | "
            f"{_ms(item.back_on_track_s)} | {'yes' if item.funnel_held else 'no'} | "
            f"{item.min_margin_m * 1000:.2f} | "
            f"{'-' if swing is None else f'{swing * 1000:.2f}'} | "
            f"{'-' if step is None else f'{step:.2f}'} |"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class DropRateResult:
    """The bisection of :func:`largest_holding_drop_rate`."""

    rate: float
    """The largest tested drop probability at which the funnel held for every seed."""
    failing_rate: float
    """The smallest tested probability at which it failed for some seed."""
    trials: tuple[tuple[float, int, bool, float], ...]
    """(probability, seed, funnel held, min margin m) of every run."""


def largest_holding_drop_rate(scenario: Scenario | None = None,
                              settings: BenchSettings | None = None,
                              seeds: Sequence[int] = (1, 2, 3), low: float = 0.0,
                              high: float = 0.5, tolerance: float = 0.005,
                              burst_frames: int = 1,
                              duration_s: float | None = None) -> DropRateResult:
    """Bisect the iid sensor-frame drop probability over the whole run (t >= 0).

    The funnel must hold for every seed at ``low`` and fail for some seed at ``high``
    (checked); the interval is halved until it is narrower than ``tolerance``.
    """
    scenario = scenario if scenario is not None else paper_scenario()
    trials: list[tuple[float, int, bool, float]] = []

    def holds(probability: float) -> bool:
        for seed in seeds:
            spec = FaultSpec("drop", 0.0, parameters={"probability": probability,
                                                      "burst_frames": burst_frames}, seed=seed)
            run = run_back_to_back(dataclasses.replace(scenario, faults=(spec,)), settings,
                                   duration_s=duration_s)
            trials.append((probability, seed, run.funnel_held,
                           float(run.kpis["ppf_min_margin_m"])))
            if not run.funnel_held:
                return False
        return True

    if not holds(low):
        raise ValueError(f"the funnel does not hold at the lower bound {low}")
    if holds(high):
        raise ValueError(f"the funnel still holds at the upper bound {high}")
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        if holds(middle):
            low = middle
        else:
            high = middle
    return DropRateResult(low, high, tuple(trials))
