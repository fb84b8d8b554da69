"""The daemon's control core, pure: frames in, frames out, time passed in.

Each received sensor frame drives one control period: receive monitor -> estimator -> state
machine -> controller step -> transmit safety gate -> valve command (which echoes the sensor
frame's E2E counter, so a lock-step emulator knows which period the command answers). A
watchdog tick (:meth:`DaemonCore.on_tick`) handles the periods in which no sensor frame came:
after the monitor's timeout (3 periods) the state machine goes to SAFE and a 0 V command is
sent. Status frames follow their own absolute schedule. Supervisor requests are authenticated
(:mod:`pneusus_hil.can.secoc`, truncated CMAC and freshness): only an accepted request changes
the enable request, which falls back to disabled 3 request periods (0.3 s) after the last
accepted one; without a verifier (no key) every request is rejected and counted.

The controller's time is the number of control periods since engagement times the period, so a
lock-step run is deterministic and equals the offline loop. The bus, the clock and logging live
in :mod:`pneusus_hil.daemon.service`; this class is what the tests drive in simulated time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pneusus_hil.can.codec import Codec, CodecError
from pneusus_hil.can.frames import (
    AdaptationFrame,
    ControllerSelection,
    DaemonState,
    FaultFlag,
    Frame,
    SensorFrame,
    StatusFrame,
    SupervisorRequest,
    ValveCommandFrame,
    saturate_count,
)
from pneusus_hil.can.monitor import MonitorSettings, ReceiveCounts, ReceiveMonitor
from pneusus_hil.can.secoc import RequestVerifier, Verdict
from pneusus_hil.control.base import ControlOutput
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.registry import make_controller
from pneusus_hil.daemon.safety_gate import SafetyGate, SafetyGateSettings
from pneusus_hil.daemon.state_machine import PeriodEvents, StateMachine, StateMachineSettings
from pneusus_hil.estimation.velocity import VelocityEstimator, VelocityEstimatorSettings
from pneusus_hil.sim.measurement import measurement_from_estimate


@dataclass(frozen=True)
class CoreSettings:
    """Everything the control core needs besides the codec (SI units)."""

    controller: str = "proposed"
    rate_hz: float = 500.0
    controller_parameters: ControllerParameters = field(default_factory=ControllerParameters)
    state_machine: StateMachineSettings = field(
        default_factory=lambda: StateMachineSettings(auto_engage=True)
    )
    safety: SafetyGateSettings = field(default_factory=SafetyGateSettings)
    estimator: VelocityEstimatorSettings | None = None
    sensor_timeout_periods: float = 3.0
    status_period_s: float = 0.02


@dataclass
class CoreCounters:
    """Counts the daemon reports (status frame, telemetry, logs)."""

    control_steps: int = 0
    watchdog_periods: int = 0
    engagements: int = 0
    non_finite_outputs: int = 0
    overruns: int = 0
    requests_accepted: int = 0
    requests_forged: int = 0
    """Requests whose MAC matched no acceptable freshness value."""
    requests_stale: int = 0
    """Authentic requests that were not fresh (replayed or delayed)."""
    requests_unauthenticated: int = 0
    """Requests received while no key is configured (all rejected)."""


class DaemonCore:
    """Pure control core of the daemon (see the module docstring)."""

    def __init__(self, settings: CoreSettings, codec: Codec,
                 verifier: RequestVerifier | None = None) -> None:
        self.settings = settings
        self.codec = codec
        self.verifier = verifier
        """Authenticates supervisor requests; ``None`` (no key) rejects every request."""
        self.period_s = 1.0 / settings.rate_hz
        self.monitor = ReceiveMonitor(
            codec,
            (SensorFrame,),
            MonitorSettings(
                timeout_periods=settings.sensor_timeout_periods, control_period_s=self.period_s
            ),
        )
        self.estimator = VelocityEstimator(settings.estimator)
        self.state_machine = StateMachine(settings.state_machine)
        self.gate = SafetyGate(settings.safety)
        self.selection = ControllerSelection.from_config_name(settings.controller)
        self.controller = make_controller(
            settings.controller, settings.controller_parameters, settings.rate_hz
        )
        self.counters = CoreCounters()
        self.enable_requested = False
        self.last_output = ControlOutput(0.0)
        self.last_voltage_v = 0.0
        self.fault_flags = FaultFlag.NONE
        self._engaged_steps = 0
        self._previous_output_finite = True
        self._last_sensor_t_s: float | None = None
        self._next_status_t_s: float | None = None
        request_spec = codec.spec(SupervisorRequest)
        self._request_id = request_spec.arbitration_id
        self.request_timeout_s = 3.0 * (request_spec.cycle_time_s or 0.1)
        self.request_receive_counts = ReceiveCounts()
        """Requests rejected before authentication (length, CRC, range)."""
        self._request_t_s: float | None = None

    @property
    def state(self) -> DaemonState:
        """The daemon state as on the bus."""
        return self.state_machine.state

    # --- inputs --------------------------------------------------------------------------
    def on_frame(self, t_s: float, arbitration_id: int, data: bytes) -> list[Frame]:
        """One received frame at monotonic time ``t_s``; returns the frames to send now."""
        if arbitration_id == self._request_id:
            self._on_request(t_s, data)
            return []
        frame = self.monitor.on_frame(t_s, arbitration_id, data)
        if not isinstance(frame, SensorFrame):
            return []
        self._last_sensor_t_s = t_s
        return [self._control_period(t_s, frame)]

    def on_tick(self, t_s: float) -> list[Frame]:
        """Watchdog and schedule at ``t_s``: a safe period if sensors are late, status if due."""
        out: list[Frame] = []
        late = self._last_sensor_t_s is None or t_s - self._last_sensor_t_s > 1.5 * self.period_s
        if late and not self.monitor.check(t_s):
            out.append(self._control_period(t_s, None))
            self._last_sensor_t_s = t_s
        if self._next_status_t_s is None:
            self._next_status_t_s = t_s
        if t_s >= self._next_status_t_s:
            out.extend(self.status_frames())
            periods = math.floor((t_s - self._next_status_t_s) / self.settings.status_period_s) + 1
            self._next_status_t_s += periods * self.settings.status_period_s
        return out

    def next_deadline_s(self) -> float:
        """The time by which :meth:`on_tick` must be called next (watchdog or status)."""
        watchdog = (self._last_sensor_t_s or 0.0) + 1.5 * self.period_s
        status = self._next_status_t_s if self._next_status_t_s is not None else 0.0
        return min(watchdog, status)

    # --- one control period --------------------------------------------------------------
    def _control_period(self, t_s: float, frame: SensorFrame | None) -> ValveCommandFrame:
        inputs_valid = self.monitor.check(t_s) and frame is not None
        estimate_ok = False
        measurement = None
        if frame is not None:
            estimate = self.estimator.update(
                frame.body_height_m, frame.wheel_height_m, self.period_s
            )
            estimate_ok = estimate.settled and estimate.body_sample_accepted
            measurement = measurement_from_estimate(estimate, frame.bellow_pressure_pa)
        else:
            self.counters.watchdog_periods += 1
        decision = self.state_machine.step(
            PeriodEvents(
                inputs_valid=inputs_valid and estimate_ok,
                inputs_fresh=inputs_valid,
                enable_requested=self._request_enables(t_s),
                controller_output_finite=self._previous_output_finite,
            )
        )
        self._previous_output_finite = True
        if decision.reset_controller:
            self.controller.reset()
            self._engaged_steps = 0
            self.counters.engagements += 1
        requested_v = 0.0
        if decision.engaged and measurement is not None:
            output = self.controller.step(self._engaged_steps * self.period_s, measurement)
            self._engaged_steps += 1
            self.counters.control_steps += 1
            if not output.valid or not math.isfinite(output.valve_voltage_v):
                self.counters.non_finite_outputs += 1
                self._previous_output_finite = False
            self.last_output = output
            requested_v = output.valve_voltage_v
        gated = self.gate.step(requested_v, self.period_s, decision.engaged)
        self.last_voltage_v = gated.voltage_v
        self.fault_flags = self._fault_flags(decision.fault_flags, gated.clamped)
        if not self.settings.state_machine.auto_engage and self._request_timed_out(t_s):
            self.fault_flags |= FaultFlag.REQUEST_TIMEOUT
        return ValveCommandFrame(
            valve_voltage_v=gated.voltage_v,
            controller=self.selection,
            daemon_state=self.state,
            sensor_counter=frame.counter if frame is not None else 0,
        )

    def _fault_flags(self, machine_flags: int, saturated: bool) -> FaultFlag:
        flags = FaultFlag(int(machine_flags) & 0xFF)
        if saturated or abs(self.last_voltage_v) >= self.settings.safety.voltage_limit_v:
            flags |= FaultFlag.VALVE_SATURATED
        if self.counters.overruns:
            flags |= FaultFlag.LOOP_OVERRUN
        return flags

    def _on_request(self, t_s: float, data: bytes) -> None:
        """Length, E2E CRC and ranges (codec), then MAC and freshness (verifier).

        The E2E counter is not checked: the freshness value is a stronger replay check, and a
        forged frame with a correct CRC must not move any receive state. Only an accepted
        request changes ``enable_requested``; it enables only the controller that runs.
        """
        try:
            request = self.codec.decode(self._request_id, data)
        except CodecError as error:
            kind = error.kind if error.kind in ("length", "crc") else "out_of_range"
            self.request_receive_counts = self.request_receive_counts + ReceiveCounts(
                **{kind: 1}
            )
            return
        assert isinstance(request, SupervisorRequest)
        if self.verifier is None:
            self.counters.requests_unauthenticated += 1
            return
        verdict = self.verifier.verify(data, request)
        if verdict is Verdict.FORGED:
            self.counters.requests_forged += 1
            return
        if verdict is Verdict.STALE:
            self.counters.requests_stale += 1
            return
        self.counters.requests_accepted += 1
        self.enable_requested = request.enable_requested and request.controller is self.selection
        self._request_t_s = t_s

    def _request_enables(self, t_s: float) -> bool:
        """The latest accepted request asks for ACTIVE and is at most 3 periods old."""
        return self.enable_requested and not self._request_timed_out(t_s)

    def _request_timed_out(self, t_s: float) -> bool:
        return self._request_t_s is None or t_s - self._request_t_s > self.request_timeout_s

    # --- status ----------------------------------------------------------------------------
    def status_frames(self) -> list[Frame]:
        """Status, adaptation and receive-diagnostics frames for the current state."""
        signals = self.last_output.signals
        parameters = self.settings.controller_parameters
        error_m = signals.get("tracking_error_m", 0.0)
        bound_m = signals.get("funnel_upper_m", parameters.performance.rho_inf_m)
        zeta = signals.get("nussbaum_zeta", 0.0)
        theta = signals.get("theta", 0.0)
        error_low, error_high = self.codec.limits(StatusFrame, "tracking_error_m")
        bound_low, bound_high = self.codec.limits(StatusFrame, "ppf_bound_m")
        zeta_low, zeta_high = self.codec.limits(AdaptationFrame, "nussbaum_gain")
        theta_low, theta_high = self.codec.limits(AdaptationFrame, "theta")
        return [
            StatusFrame(
                daemon_state=self.state,
                fault_flags=self.fault_flags,
                tracking_error_m=_clip(error_m, error_low, error_high),
                ppf_bound_m=_clip(bound_m, bound_low, bound_high),
                overrun_count=saturate_count(self.counters.overruns),
            ),
            AdaptationFrame(
                nussbaum_gain=_clip(zeta, zeta_low, zeta_high),
                theta=_clip(theta, theta_low, theta_high),
            ),
            (self.monitor.counts() + self.request_receive_counts).diagnostics_frame(),
        ]


def _clip(value: float, low: float, high: float) -> float:
    """Clamp a telemetry value into its DBC range; non-finite becomes 0."""
    if not math.isfinite(value):
        return 0.0
    return min(max(value, low), high)
