"""The daemon's control core, pure: frames in, frames out, time passed in.

Each received sensor frame drives one control period: receive monitor -> estimator -> state
machine -> controller step -> transmit safety gate -> valve command (which echoes the sensor
frame's E2E counter, so a lock-step emulator knows which period the command answers). A
watchdog tick (:meth:`DaemonCore.on_tick`) handles the periods in which no sensor frame came:
after the monitor's timeout (3 periods) the state machine goes to SAFE and a 0 V command is
sent. Status frames follow their own absolute schedule (:mod:`pneusus_hil.daemon.core_status`).
Supervisor requests are authenticated before they change anything
(:mod:`pneusus_hil.daemon.supervisor_requests`).

Authenticated streams (optional, ``[security] authenticate_sensor_frames`` and
``authenticate_valve_commands``; :mod:`pneusus_hil.can.secoc`): with a ``sensor_verifier`` a
sensor frame is only buffered when it arrives; the SensorAuthentication frame that follows it
runs the period if its MAC and freshness check out, and only then does the data frame reach
the receive monitor. An unauthenticated, forged or replayed sensor frame never moves any
receive state and never reaches the controller, so injected frames cannot make the sensor
unhealthy either. With a ``command_sender`` every valve command is followed by its
CommandAuthentication frame.

Reactions to faults (decided in :mod:`pneusus_hil.daemon.fault_reactions`, measured in
:mod:`pneusus_hil.faults.reactions`):

* one or two missing sensor frames while ACTIVE (``hold_missing_periods``, default 2): degraded
  operation, 1.5 periods after the last frame the period runs on the held estimate (heights
  extrapolated with the estimated velocities), so the controller's time keeps pace with the
  plant; the next frame is accepted across the counter gap. A third missing frame is the
  monitor's timeout: SAFE, 0 V;
* longer gaps (``bridge_limit_periods``, up to 6; off by default): while the road model says
  it is safe (:meth:`DaemonCore.road_allows_bridging`: the estimate settled, the estimator's
  road no rougher than ``bridge_road_class``) the periods go on running on the model-based
  prediction, up to the limit; the receive monitor's timeout is then ``bridge_limit_periods
  + 1`` periods and stays the hard stop, and whenever the road model does not allow the bridge
  the ordinary ``sensor_timeout_periods`` sends the daemon SAFE as before;
* a frame that fails length, CRC, counter or range never reaches the estimator; repeated
  failures make the message unhealthy (score 5) and the inputs invalid: SAFE;
* PPF-based controllers (ppf, proposed): when the measured e1 stays on or outside the
  controller's funnel for ``funnel_loss_periods`` (default 5), its guarantee is lost and the
  output counts as invalid: SAFE, then re-engagement with a fresh funnel (a re-planning
  funnel is touched only beyond its widest plan, and not at all where the controller's
  reference may move there: ``[controller.funnel] beyond_widest``);
* a sensor reading at the edge of its DBC range sets ``MEASUREMENT_RANGE`` in the status. A
  saturated pressure is not SAFE (in the plant model, 0 V at a large negative bellow pressure
  diverges): a command that would drive it further out (venting at the bottom of the range,
  filling at the top) becomes 0 V (:meth:`DaemonCore.guard_pressure_range`). A saturated
  height makes the inputs invalid: SAFE until both heights are back in range (the absolute
  heights leave their range together on a road whose level moves beyond it, and the estimate
  built on clipped heights is not one to control on);
* SAFE -> STANDBY after ``valid_periods_to_recover`` good periods, then ACTIVE (controller
  reset) if engagement is wanted.

The controller's time is the number of control periods since engagement times the period, so a
lock-step run is deterministic and equals the offline loop. The bus, the clock and logging live
in :mod:`pneusus_hil.daemon.service`; this class is what the tests drive in simulated time.
Its settings and counters are in :mod:`pneusus_hil.daemon.core_settings`; the supervisor
requests, the status and the fault reactions are mixed into :class:`DaemonCore` from the
modules named above, whose state its constructor sets up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

from pneusus_hil.can.codec import Codec, CodecError
from pneusus_hil.can.frames import (
    ControllerSelection,
    CornerLayoutFrame,
    DaemonState,
    FaultFlag,
    Frame,
    ReceiveDiagnosticsFrame,
    SensorAuthenticationFrame,
    SensorFrame,
    SupervisorRequest,
    ValveCommandFrame,
)
from pneusus_hil.can.monitor import MonitorSettings, ReceiveCounts, ReceiveMonitor
from pneusus_hil.can.secoc import RequestVerifier, StreamSender, StreamVerifier
from pneusus_hil.control.base import Controller, ControlOutput, Measurement
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller
from pneusus_hil.daemon.core_settings import (
    COMPUTATION_FAILURE_CAUSE,
    SATURATED_HEIGHT_CAUSE,
    STUCK_READING_CAUSE,
    CoreCounters,
    CoreSettings,
    EstimationCounts,
    safe_cause,
)
from pneusus_hil.daemon.core_settings import (
    MAXIMUM_BRIDGE_PERIODS as MAXIMUM_BRIDGE_PERIODS,  # re-exported: defined there
)
from pneusus_hil.daemon.core_status import StatusReporting
from pneusus_hil.daemon.fault_reactions import FaultReactions
from pneusus_hil.daemon.safety_gate import SafetyGate
from pneusus_hil.daemon.state_machine import PeriodEvents, StateMachine
from pneusus_hil.daemon.stuck_readings import StuckReadingDetector
from pneusus_hil.daemon.supervisor_requests import SupervisorRequests
from pneusus_hil.estimation.measurement import controller_mass_kg, measurement_from_estimate
from pneusus_hil.estimation.model_based import estimator_for
from pneusus_hil.estimation.model_design import iso8608_road_intensity_m2_s
from pneusus_hil.estimation.static_pressure import StaticPressureEstimator
from pneusus_hil.estimation.velocity import VelocityEstimate

AUTHENTICATION_WAIT_PERIODS = 0.5
"""How long a late sensor frame waits for its authentication frame before the period is
bridged on the held estimate (the MAC frame follows the data frame at once on the bus)."""


_SAFE = DaemonState.SAFE
"""Looked up once: an enum member's look-up costs about 0.1 us, per period."""


class ReceivedFrame(Protocol):
    """A frame as it came off the bus (a ``can.Message`` is one)."""

    arbitration_id: int
    data: bytes | bytearray


class DaemonCore(SupervisorRequests, StatusReporting, FaultReactions):
    """Pure control core of the daemon (see the module docstring).

    ``persist_freshness`` (if given) is called with the freshness value of every authentic,
    fresh supervisor request before the request is acted upon; it returns whether the value was
    stored. A request whose freshness could not be stored is refused (counted in
    ``requests_unpersisted``): after a restart it could be replayed. The service passes the
    freshness store's save; the core itself never touches a file.
    """

    def __init__(self, settings: CoreSettings, codec: Codec,
                 verifier: RequestVerifier | None = None,
                 persist_freshness: Callable[[int], bool] | None = None,
                 sensor_verifier: StreamVerifier | None = None,
                 command_sender: StreamSender | None = None) -> None:
        self.settings = settings
        self.codec = codec
        self.verifier = verifier
        """Authenticates supervisor requests; ``None`` (no key) rejects every request."""
        self.persist_freshness = persist_freshness
        self.degraded = False
        """A degraded mode is on (set by the service: not recording, freshness store not
        writable, bus reconnected...): reported as the INTERNAL fault bit of the status."""
        self.sensor_verifier = sensor_verifier
        """Authenticates sensor frames; ``None``: E2E only (the default)."""
        self.command_sender = command_sender
        """Authenticates valve commands; ``None``: no CommandAuthentication frames."""
        self._sensor_id = codec.spec(SensorFrame).arbitration_id
        self._sensor_authentication_id = codec.spec(SensorAuthenticationFrame).arbitration_id
        self._buffered_sensor_t_s: float | None = None
        """When the first sensor frame since the last period was buffered for authentication."""
        self.period_s = 1.0 / settings.rate_hz
        self._bridge_periods = max(settings.hold_missing_periods, settings.bridge_limit_periods)
        """The longest gap bridged on the held estimate (the hold, or the model's bridge)."""
        self._soft_timeout_s = settings.sensor_timeout_periods * self.period_s
        """Past this since the last frame, only a bridge the road model allows continues."""
        self.monitor = ReceiveMonitor(
            codec,
            (SensorFrame,),
            MonitorSettings(
                timeout_periods=max(settings.sensor_timeout_periods, self._bridge_periods + 1),
                control_period_s=self.period_s,
                max_delta_counter=self._bridge_periods + 1,
            ),
        )
        # Designed for the control period now (30-100 ms), not in the first period.
        self.estimator = estimator_for(settings.controller_parameters, settings.validator,
                                       settings.estimator, period_s=self.period_s)
        self.static_pressure = StaticPressureEstimator(settings.static_pressure)
        self._bridge_intensity_m2_s = iso8608_road_intensity_m2_s(
            settings.bridge_road_class, self.estimator.settings.speed_m_s)
        self._last_received_t_s: float | None = None
        """When the latest sensor frame came (the held periods do not move it)."""
        self.state_machine = StateMachine(settings.state_machine)
        self.gate = SafetyGate(settings.safety)
        self.selection = ControllerSelection.from_config_name(settings.controller)
        switchable = (CONTROLLER_NAMES if settings.switchable_controllers is None
                      else settings.switchable_controllers)
        self.controllers: dict[ControllerSelection, Controller] = {
            ControllerSelection.from_config_name(name): make_controller(
                name, settings.controller_parameters, settings.rate_hz)
            for name in dict.fromkeys((settings.controller, *switchable))
        }
        """Every controller the core may run, built at start (see ``switchable_controllers``;
        the configured one is always among them)."""
        self.switchable = frozenset(
            ControllerSelection.from_config_name(name) for name in switchable)
        self.controller = self.controllers[self.selection]
        self._pending_selection: ControllerSelection | None = None
        """The controller an accepted request selected, switched to at the next period."""
        self.last_requested_v = math.nan
        """The controller's command in the latest control period before the safety gate (V);
        NaN when the controller did not run."""
        self.last_estimate: VelocityEstimate | None = None
        """The estimator's latest estimate (of the latest sensor frame, or of its restart):
        what the controller was given (telemetry reads it)."""
        self.counters = CoreCounters()
        self._earlier_estimation = EstimationCounts()
        """The estimator's counts before its latest reset (a failed period resets it)."""
        self.enable_requested = False
        self.last_output = ControlOutput(0.0)
        self.last_voltage_v = 0.0
        self.fault_flags = FaultFlag.NONE
        self._engaged_steps = 0
        self._previous_output_finite = True
        self._last_sensor_t_s: float | None = None
        self._last_tick_t_s = -math.inf
        self._next_status_t_s: float | None = None
        self._status_count = 0
        self._layout_every = max(1, round(1.0 / settings.status_period_s))
        diagnostics_period_s = codec.spec(ReceiveDiagnosticsFrame).cycle_time_s or 0.1
        self._diagnostics_every = max(1, round(diagnostics_period_s / settings.status_period_s))
        self._corner_layout_id = codec.spec(CornerLayoutFrame).arbitration_id
        self.peer_fingerprint: int | None = None
        """The corner's wire-layout fingerprint as last received (``None``: not yet)."""
        request_spec = codec.spec(SupervisorRequest)
        self._request_id = request_spec.arbitration_id
        self.request_timeout_s = 3.0 * (request_spec.cycle_time_s or 0.1)
        self.request_receive_counts = ReceiveCounts()
        """Requests rejected before authentication (length, CRC, range)."""
        self._request_t_s: float | None = None
        if not 0 <= settings.hold_missing_periods <= 2:
            raise ValueError("hold_missing_periods is 0..2 (the sensor times out after 3)")
        self._held = 0
        self._estimate_suspect = True
        """Since the last engagement a period ran without a sensor frame (the estimator bridged
        the gap on the held pressure) or the controller's output was invalid (its view of the
        plant, the estimate included, may be what failed); also before the first engagement
        (a lock-step emulator's plant stands still in its pre-roll): the next engagement
        restarts the estimator. Otherwise (a forced SAFE, a disable and enable, a controller
        switch) the estimate stays, since a restart's acquisition transient would reach the
        newly started controller."""
        self._last_frame: SensorFrame | None = None
        self._touches = 0
        self._touch_run = 0
        self._sensor_limits = tuple(
            bound for name in ("body_height_m", "wheel_height_m", "bellow_pressure_pa")
            for bound in codec.limits(SensorFrame, name)
        )
        """The DBC ranges of the body height, wheel height and bellow pressure: (low, high)
        of each, in that order."""
        self.stuck_readings = StuckReadingDetector(settings.stuck_readings, self.period_s,
                                                   self._sensor_limits)

    @property
    def state(self) -> DaemonState:
        """The daemon state as on the bus."""
        return self.state_machine.state

    def estimation_counts(self) -> EstimationCounts:
        """The run's rejected height samples and estimator restarts (the summary's)."""
        estimator = self.estimator
        return self._earlier_estimation + EstimationCounts(
            estimator.rejected_body_samples, estimator.rejected_wheel_samples,
            estimator.implausible_restarts, estimator.numeric_restarts)

    # --- inputs --------------------------------------------------------------------------
    def iterate(self, t_s: float, message: ReceivedFrame | None = None) -> list[Frame]:
        """One loop iteration at monotonic time ``t_s``: the received ``message`` (if any),
        then the watchdog and status schedule. Returns every frame to send now. This is the
        one driver of the core: the service, replay, the fault bench and the benchmarks call
        it exactly like this."""
        out = [] if message is None else self.on_frame(t_s, message.arbitration_id,
                                                       bytes(message.data))
        return out + self.on_tick(t_s)

    def on_frame(self, t_s: float, arbitration_id: int, data: bytes) -> list[Frame]:
        """One received frame at monotonic time ``t_s``; returns the frames to send now."""
        if arbitration_id == self._request_id:
            self._on_request(t_s, data)
            return []
        if arbitration_id == self._corner_layout_id:
            self._on_corner_layout(data)  # and the monitor counts it as every other frame
        if self.sensor_verifier is not None:
            if arbitration_id == self._sensor_id:
                self.sensor_verifier.on_data(data)  # unchecked until its authentication
                if self._buffered_sensor_t_s is None:
                    self._buffered_sensor_t_s = t_s
                return []
            if arbitration_id == self._sensor_authentication_id:
                authenticated = self._authenticated_sensor_data(data)
                if authenticated is None:
                    return []
                arbitration_id, data = self._sensor_id, authenticated
        frame = self.monitor.on_frame(t_s, arbitration_id, data)
        if not isinstance(frame, SensorFrame):
            return []
        self._last_sensor_t_s = self._last_received_t_s = t_s
        self._held = 0
        self._last_frame = frame
        self._buffered_sensor_t_s = None
        return self._period_frames(t_s, frame)

    def on_tick(self, t_s: float) -> list[Frame]:
        """Watchdog and schedule at ``t_s``: a safe period if sensors are late, status if due."""
        out: list[Frame] = []
        self._last_tick_t_s = t_s
        late = self._last_sensor_t_s is None or t_s - self._last_sensor_t_s > 1.5 * self.period_s
        if late and not self.monitor.check(t_s):
            out.extend(self._period_frames(t_s, None))
            self._last_sensor_t_s = t_s
        elif late and self._may_hold() and not self._awaiting_authentication(t_s):
            assert self._last_sensor_t_s is not None
            out.extend(self._period_frames(t_s, None, held=True))
            self._last_sensor_t_s += self.period_s  # the time the missing frame was due
        elif late and self._past_soft_timeout(t_s):  # not bridged: the ordinary timeout
            out.extend(self._period_frames(t_s, None))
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
        # A late frame whose message has not timed out yet changes nothing until the monitor's
        # timeout: look again a quarter period later instead of spinning on recv(timeout=0).
        watchdog = max(watchdog, self._last_tick_t_s + 0.25 * self.period_s)
        status = self._next_status_t_s if self._next_status_t_s is not None else 0.0
        return min(watchdog, status)

    # --- authenticated streams -----------------------------------------------------------
    def _awaiting_authentication(self, t_s: float) -> bool:
        """A late sensor frame came and its MAC frame is due within half a period: do not
        bridge the period on the held estimate in the meantime (the period would run twice
        and the controller's time would run ahead of the plant). Only the hold waits; the
        timeout to SAFE never does, so injected frames cannot postpone it."""
        since = self._buffered_sensor_t_s
        if since is None:
            return False
        if t_s - since < AUTHENTICATION_WAIT_PERIODS * self.period_s:
            return True
        self._buffered_sensor_t_s = None  # it never came: bridge as for a lost frame
        return False

    def _authenticated_sensor_data(self, data: bytes) -> bytes | None:
        """The sensor frame that the SensorAuthentication frame ``data`` vouches for, or None."""
        assert self.sensor_verifier is not None
        try:
            authentication = self.codec.decode(self._sensor_authentication_id, data)
        except CodecError:
            self.sensor_verifier.reject_malformed()
            return None
        assert isinstance(authentication, SensorAuthenticationFrame)
        return self.sensor_verifier.verify(authentication.freshness_value,
                                           authentication.authenticator)

    def _command_frames(self, command: ValveCommandFrame) -> list[Frame]:
        """The command, followed by its CommandAuthentication frame when commands are secured
        (the MAC does not cover the E2E counter and CRC the packer writes afterwards)."""
        if self.command_sender is None:
            return [command]
        return [command, self.command_sender.authenticate(self.codec.encode(command))]

    # --- one control period --------------------------------------------------------------
    def _period_frames(self, t_s: float, frame: SensorFrame | None,
                       held: bool = False) -> list[Frame]:
        """The frames of one control period (:meth:`_control_period`). A period whose
        arithmetic fails (an overflow, a value out of a function's domain: an input the
        estimation or a controller could not take) ends in SAFE at 0 V, counted, with the
        estimation restarted, and the ordinary recovery follows; the process keeps running.
        The estimator and the controllers guard themselves (README, the wheel hop that once
        stopped the daemon); this is the net under them. Any other exception is a bug and
        still ends the process through the service's fail-safe."""
        try:
            return self._command_frames(self._control_period(t_s, frame, held))
        except (ArithmeticError, ValueError):
            self.counters.computation_failures += 1
            if self.state_machine.state is not _SAFE:
                episodes = self.counters.safe_episodes
                episodes[COMPUTATION_FAILURE_CAUSE] = episodes.get(
                    COMPUTATION_FAILURE_CAUSE, 0) + 1
            self._earlier_estimation = self.estimation_counts()
            self.estimator.reset()
            self._estimate_suspect = True
            # the command only: status frames keep their schedule (on_tick), so a failure
            # that repeats every period does not add to the bus load
            return self._command_frames(self._safe_command(FaultFlag.INTERNAL))

    def _control_period(self, t_s: float, frame: SensorFrame | None,
                        held: bool = False) -> ValveCommandFrame:
        """One period on ``frame``; ``None``: a watchdog period (SAFE), or with ``held`` a
        degraded period on the estimate held from the last frame (heights extrapolated with
        the estimated velocities, the last pressure)."""
        fresh = self.monitor.all_valid if held else self.monitor.check(t_s)
        inputs_valid = fresh and (frame is not None or held) and not self.peer_layout_differs
        estimate_ok = False
        measurement = None
        if frame is not None:
            pressure_pa = self.static_pressure.update(  # gauge -> deviation from static
                frame.bellow_pressure_pa, frame.body_height_m, frame.wheel_height_m,
                self.period_s)
            estimate = self.estimator.update(
                frame.body_height_m, frame.wheel_height_m, self.period_s,
                bellow_pressure_pa=pressure_pa,
                static_pressure_pa=self.static_pressure.static_pressure_pa,
            )
            self.last_estimate = estimate
            estimate_ok = estimate.settled and estimate.body_sample_accepted
            measurement = measurement_from_estimate(
                estimate, pressure_pa, controller_mass_kg(self.estimator))
        elif held:
            measurement, estimate_ok = self._held_measurement()
            self._estimate_suspect = True
        else:
            self.counters.watchdog_periods += 1
            self._estimate_suspect = True
        at_limit, heights_at_limit = self._at_sensor_limit(frame)
        # last_voltage_v: what the valve has applied since the previous frame
        stuck = frame is not None and True in self.stuck_readings.update(
            frame.body_height_m, frame.wheel_height_m, frame.bellow_pressure_pa,
            self.last_voltage_v)
        if stuck:
            self.counters.stuck_reading_periods += 1
        if heights_at_limit or stuck:
            self._estimate_suspect = True
        decision = self.state_machine.step(
            PeriodEvents(
                inputs_valid=(inputs_valid and estimate_ok and not heights_at_limit
                              and not stuck),
                inputs_fresh=inputs_valid,
                enable_requested=self._request_enables(t_s),
                controller_output_finite=self._previous_output_finite,
            )
        )
        self._previous_output_finite = True
        if decision.state is _SAFE and decision.previous_state is not _SAFE:
            cause = (SATURATED_HEIGHT_CAUSE if heights_at_limit
                     else STUCK_READING_CAUSE if stuck else safe_cause(decision.safe_reason))
            self.counters.safe_episodes[cause] = self.counters.safe_episodes.get(cause, 0) + 1
        switched = self._switch_if_requested()
        if decision.reset_controller:
            bumpless = self.settings.bumpless_engagement
            if frame is not None and (self._estimate_suspect or not bumpless):
                self.last_estimate = self.estimator.restart()
                measurement = measurement_from_estimate(
                    self.last_estimate, self.static_pressure.deviation_pa,
                    controller_mass_kg(self.estimator),
                )
            self._start_controller(measurement)
            self._estimate_suspect = False
            self.counters.engagements += 1
        elif switched and decision.engaged:
            self._start_controller(measurement)
        requested_v = 0.0
        self.last_requested_v = math.nan
        if decision.engaged and measurement is not None:
            output = self.controller.step(self._engaged_steps * self.period_s, measurement)
            self._engaged_steps += 1
            self.counters.control_steps += 1
            if not output.valid or not math.isfinite(output.valve_voltage_v):
                self.counters.non_finite_outputs += 1
                self._previous_output_finite = False
                self._estimate_suspect = True
            elif self._funnel_lost():
                self.counters.funnel_losses += 1
                self._previous_output_finite = False
                self._estimate_suspect = True
            self.last_output = output
            requested_v = output.valve_voltage_v
            self.last_requested_v = requested_v
        if at_limit:
            requested_v = self.guard_pressure_range(frame, requested_v)
        gated = self.gate.step(requested_v, self.period_s, decision.engaged)
        self.last_voltage_v = gated.voltage_v
        self.fault_flags = self._fault_flags(decision.fault_flags, gated.clamped)
        if not self.settings.state_machine.auto_engage and self._request_timed_out(t_s):
            self.fault_flags |= FaultFlag.REQUEST_TIMEOUT
        if at_limit:
            self.fault_flags |= FaultFlag.MEASUREMENT_RANGE
        return ValveCommandFrame(
            valve_voltage_v=gated.voltage_v,
            controller=self.selection,
            daemon_state=decision.state,  # self.state: nothing changed it since the step
            sensor_counter=frame.counter if frame is not None else 0,
        )

    def _start_controller(self, measurement: Measurement | None) -> None:
        """(Re)start the controller that runs: its time from zero, the funnel supervision
        cleared; from the measurement and the gate's last voltage when bumpless."""
        if measurement is None or not self.settings.bumpless_engagement:
            self.controller.reset()
        else:
            self.controller.reset(measurement, self.gate.previous_voltage_v,
                                  self.settings.safety.rate_limit_v_s)
        self._engaged_steps = 0
        self._touches = self._touch_run = 0

    def fail_safe(self, reason: FaultFlag = FaultFlag.INTERNAL) -> list[Frame]:
        """Go to SAFE now and return the frames that say so: a 0 V command (SAFE) and the
        status frames. The service sends them before it stops or when a failure outside a
        control period was caught; the safety gate's memory returns to 0 V."""
        return [*self._command_frames(self._safe_command(reason)), *self.status_frames()]

    def _safe_command(self, reason: FaultFlag) -> ValveCommandFrame:
        """SAFE now for ``reason``: the 0 V command, the gate's memory at 0 V."""
        self.state_machine.force_safe(reason)
        gated = self.gate.step(0.0, self.period_s, False)
        self.last_voltage_v = gated.voltage_v
        self.fault_flags = self._fault_flags(reason, False)
        return ValveCommandFrame(
            valve_voltage_v=gated.voltage_v,
            controller=self.selection,
            daemon_state=self.state,
            sensor_counter=self._last_frame.counter if self._last_frame is not None else 0,
        )
