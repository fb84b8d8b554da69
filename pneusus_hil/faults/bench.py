"""Back-to-back bench: an :class:`EmulatorCore` and a :class:`DaemonCore` in one process.

No bus and no clock: the emulator's encoded sensor frames go through the fault injector
(:mod:`plant_emulator.faults`) to the daemon core at their (possibly delayed) delivery times,
and every valve command the daemon core returns is encoded and handed straight back to the
emulator. Time is simulated: bench time ``tau`` (s) runs from 0 through a pre-roll, plant time
``t = tau - preroll_s`` starts when the daemon first answers ACTIVE, as in the emulator service.
Without the pre-roll (``BenchSettings.preroll`` False) plant time starts with the first frame
and the plant runs at the daemon's 0 V until it engages, as on a car whose daemon starts, or
restarts, while it drives.

Per control period k (period ``T``), in bench time ``[tau_k, tau_k + T)``:

1. the sensor frame of the plant state at t_k is packed (E2E counter and CRC), passed through
   the bus faults and scheduled for delivery ``tau_k + delay``; babbling frames of the period
   are scheduled at their own times;
2. the daemon core iterates (:meth:`DaemonCore.iterate`, as in the service) on every delivery
   at its time and, without a frame, at ``ticks_per_period`` evenly spaced times (deliveries
   first at equal times);
3. every command it returns reaches the emulator at the same bench time; the emulator applies
   the latest valid one of the period and holds it by its hold rule (real-time semantics: any
   valid command counts, not only the answer to this period's frame);
4. the emulator integrates the plant over the period (valve faults act here).

Bus arbitration is not modelled: a babbling node's frames are delivered besides the sensor
frames and do not delay them. The command path has no faults.

Besides the scenario's faults the bench can force the daemon SAFE at given plant times
(``BenchSettings.forced_safe_s``: :meth:`DaemonCore.fail_safe`, as the service does after a
failure outside a control period) and deliver supervisor requests (``requests``: raw payloads
at plant times, delivered at the start of their period before the sensor frame, to a core
built with the bench's ``verifier``). Per period it records the daemon state, the controller
that ran and its command before the safety gate (``requested_voltage_v``, NaN when it did not
run), so the bumpless measures (:mod:`pneusus_hil.faults.reactions`) can be taken.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plant_emulator.core import EmulatorCore
from plant_emulator.faults import Delivery, DeliveryQueue, FaultInjector, injector_for
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import SensorFrame, SupervisorRequest, ValveCommandFrame
from pneusus_hil.can.secoc import RequestVerifier
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.sim.comparison import plant_kpis
from pneusus_hil.sim.scenario import Scenario, daemon_estimation_settings, daemon_static_pressure


def corner_core_settings(scenario: Scenario, controller: str, rate_hz: float = 500.0,
                         **settings: Any) -> CoreSettings:
    """The daemon core's settings for the corner of ``scenario``, as a daemon configured for it
    would run: its controller parameters, its static-pressure reference and the estimator's
    plant (as the offline sensor path takes them); ``settings`` sets any other
    :class:`CoreSettings` field (or replaces one of these). ``CoreSettings()`` alone is the
    paper corner's daemon: on a physical corner its ``zero`` static pressure takes the whole
    static pressure for an error (README, Deployment)."""
    estimator, validator = daemon_estimation_settings(scenario)
    values: dict[str, Any] = {
        "controller": controller, "rate_hz": rate_hz,
        "controller_parameters": scenario.controller,
        "static_pressure": daemon_static_pressure(scenario),
        "estimator": estimator, "validator": validator,
    }
    values.update(settings)
    return CoreSettings(**values)


@dataclass(frozen=True)
class BenchSettings:
    """How the bench runs.

    Attributes:
        core: the daemon core's settings (controller, rate, state machine, ...).
        ticks_per_period: watchdog ticks of the daemon core per control period (>= 1).
        preroll_limit_s: longest pre-roll (bench time) before the run is declared failed.
        preroll: hold the plant at t = 0 until the daemon is ACTIVE (the emulator service's
            pre-roll); False: the plant runs from the first frame (module docstring).
    """

    core: CoreSettings = field(default_factory=CoreSettings)
    ticks_per_period: int = 4
    preroll_limit_s: float = 5.0
    preroll: bool = True
    forced_safe_s: tuple[float, ...] = ()
    """Plant times (s) at which the daemon core is forced SAFE (its ``fail_safe``)."""

    def __post_init__(self) -> None:
        if self.ticks_per_period < 1:
            raise ValueError("ticks_per_period must be at least 1")
        if not self.preroll_limit_s > 0.0:
            raise ValueError("preroll_limit_s must be positive")
        if not all(math.isfinite(t) and t >= 0.0 for t in self.forced_safe_s):
            raise ValueError("forced_safe_s are plant times >= 0 s")


@dataclass
class BenchRun:
    """A finished run: true-state series, per-period daemon state, KPIs and both cores."""

    scenario: Scenario
    series: dict[str, np.ndarray]
    """Plant columns (true state, commanded voltage), plus per period ``daemon_state``, the
    ``controller`` code that ran (or was selected), ``requested_voltage_v`` (the controller's
    command before the safety gate, NaN when it did not run) and the true
    ``tracking_error_m`` and its funnel edges ``funnel_upper_m``/``funnel_lower_m``."""
    kpis: dict[str, float]
    preroll_s: float
    core: DaemonCore
    emulator: EmulatorCore
    injector: FaultInjector | None

    @property
    def funnel_held(self) -> bool:
        """e1 stayed strictly inside the funnel over the whole run (and nothing diverged)."""
        return (self.kpis["ppf_violation_samples"] == 0
                and self.emulator.divergence_time_s is None)


class BackToBackBench:
    """One run of ``scenario`` (see the module docstring); call :meth:`run` once."""

    def __init__(self, scenario: Scenario, settings: BenchSettings | None = None,
                 injector: FaultInjector | None = None, duration_s: float | None = None,
                 codec: Codec | None = None, verifier: RequestVerifier | None = None,
                 requests: Sequence[tuple[float, bytes]] = ()) -> None:
        self.settings = settings if settings is not None else BenchSettings()
        self.codec = codec if codec is not None else Codec.from_dbc()
        self.scenario = scenario
        self.period_s = 1.0 / self.settings.core.rate_hz
        if injector is None:
            injector = injector_for(scenario.faults, self.codec)
        self.injector = injector
        self.core = DaemonCore(self.settings.core, self.codec, verifier)
        self._request_id = self.codec.spec(SupervisorRequest).arbitration_id
        self._requests = sorted(requests, key=lambda item: item[0])
        self._forced_safe_s = sorted(self.settings.forced_safe_s)
        self.emulator = EmulatorCore(scenario, self.period_s, self.codec,
                                     duration_s=duration_s, faults=injector)
        self.emulator.expect_answer_to(None)
        self._sensor_packer = FramePacker(self.codec)
        self._command_packer = FramePacker(self.codec)
        self._sensor_id = self.codec.spec(SensorFrame).arbitration_id
        self._queue = DeliveryQueue()
        self._states = np.zeros(self.emulator.step_count, dtype=int)
        self._controllers = np.zeros(self.emulator.step_count, dtype=int)
        self._requested = np.full(self.emulator.step_count, np.nan)
        self._references = np.full(self.emulator.step_count, np.nan)

    def run(self) -> BenchRun:
        """Pre-roll to ACTIVE (unless ``preroll`` is off), then every period to the end of
        the scenario."""
        tau_s = 0.0
        if self.settings.preroll:
            while True:
                self._exchange(tau_s, None)
                tau_s += self.period_s
                if self.emulator.engaged_answer_pending:
                    break
                self.emulator.discard_pending()
                if tau_s > self.settings.preroll_limit_s:
                    raise RuntimeError(f"the daemon core was not ACTIVE after {tau_s:.3f} s")
            self._record_and_advance()
        preroll_s = tau_s
        while not self.emulator.finished:
            self._exchange(tau_s, self.emulator.t_s)
            tau_s += self.period_s
            self._record_and_advance()
        return self._result(preroll_s)

    # -- one period ------------------------------------------------------------------------

    def _exchange(self, tau_s: float, plant_t_s: float | None) -> None:
        """Send the sensor frame of the current state and run the daemon for one period.

        ``plant_t_s`` is ``None`` in the pre-roll: no bus faults there.
        """
        if plant_t_s is not None:
            self._supervise(tau_s, plant_t_s)
        message = self._sensor_packer.pack(self.emulator.sensor_frame())
        data = bytes(message.data)
        if self.injector is None or plant_t_s is None:
            frames = [(0.0, Delivery(0.0, self._sensor_id, data))]
        else:
            frames = self.injector.period_frames(plant_t_s, self.period_s, self._sensor_id, data)
        self._queue.push_period(tau_s, frames)
        ticks = self.settings.ticks_per_period
        for index in range(ticks):
            tick_s = tau_s + index * self.period_s / ticks
            for at_s, delivery in self._queue.pop_due(tick_s):
                self._route(at_s, self.core.iterate(at_s, delivery))
            self._route(tick_s, self.core.iterate(tick_s))
        end_s = tau_s + self.period_s
        for at_s, delivery in self._queue.pop_due(end_s, inclusive=False):
            self._route(at_s, self.core.iterate(at_s, delivery))

    def _supervise(self, tau_s: float, plant_t_s: float) -> None:
        """The forced SAFE episodes and supervisor requests due in this period."""
        due_s = plant_t_s + 0.5 * self.period_s
        while self._forced_safe_s and self._forced_safe_s[0] < due_s:
            self._forced_safe_s.pop(0)
            self._route(tau_s, self.core.fail_safe())
        while self._requests and self._requests[0][0] < due_s:
            _, data = self._requests.pop(0)
            self._route(tau_s, self.core.on_frame(tau_s, self._request_id, data))

    def _route(self, tau_s: float, frames: list) -> None:
        for frame in frames:
            if isinstance(frame, ValveCommandFrame):
                message = self._command_packer.pack(frame)
                self.emulator.on_command_data(tau_s, message.arbitration_id, bytes(message.data))

    def _record_and_advance(self) -> None:
        index = self.emulator.index
        self._states[index] = int(self.core.state)
        self._controllers[index] = int(self.core.selection)
        self._requested[index] = self.core.last_requested_v
        self._references[index] = self.core.last_output.signals.get("reference_height_m", np.nan)
        self.emulator.advance()

    def _result(self, preroll_s: float) -> BenchRun:
        series = self.emulator.series()
        rows = len(series["time_s"])
        series["daemon_state"] = self._states[:rows].astype(float)
        series["controller"] = self._controllers[:rows].astype(float)
        series["requested_voltage_v"] = self._requested[:rows].copy()
        funnel = self.scenario.controller.performance
        desired_m = self.scenario.controller.desired_height_m
        rho = np.array([funnel.rho_m(float(t)) for t in series["time_s"]])
        series["tracking_error_m"] = series["body_height_m"] - desired_m
        # The controller in charge's own x_d where it reports one (a road-following reference
        # moves), else the scenario's: its own tracking error.
        references = self._references[:rows]
        series["controller_reference_height_m"] = np.where(np.isfinite(references), references,
                                                           desired_m)
        series["own_tracking_error_m"] = (series["body_height_m"]
                                          - series["controller_reference_height_m"])
        series["funnel_upper_m"] = funnel.kappa_upper * rho
        series["funnel_lower_m"] = -funnel.kappa_lower * rho
        kpis = plant_kpis(series, self.scenario, self.emulator.divergence_time_s)
        return BenchRun(self.scenario, series, kpis, preroll_s, self.core, self.emulator,
                        self.injector)


def run_back_to_back(scenario: Scenario, settings: BenchSettings | None = None,
                     injector: FaultInjector | None = None,
                     duration_s: float | None = None, verifier: RequestVerifier | None = None,
                     requests: Sequence[tuple[float, bytes]] = ()) -> BenchRun:
    """Run ``scenario`` back to back with its fault schedule (or ``injector``), and the
    supervisor ``requests`` (plant time s, payload) for a core with ``verifier``."""
    return BackToBackBench(scenario, settings, injector, duration_s,
                           verifier=verifier, requests=requests).run()
