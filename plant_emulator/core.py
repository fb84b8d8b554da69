"""The plant emulator's pure core: plant state, sensor frames, command validity and hold rule.

No clock, no bus: every time is passed in. One :class:`EmulatorCore` runs one scenario at one
control period ``period_s``. Per period k (plant time t_k = k * period_s, exactly as the offline
loop :func:`pneusus_hil.sim.closed_loop.run_closed_loop`):

1. :meth:`EmulatorCore.sensor_frame` gives the sensor sample of the state at t_k;
2. valve commands are fed in with :meth:`EmulatorCore.on_command_data` (raw payload) or
   :meth:`EmulatorCore.on_command` (a decoded frame); a command is *valid* when it passes the
   receive monitor (:class:`pneusus_hil.can.monitor.ReceiveMonitor`: length, E2E CRC, E2E
   counter, DBC ranges) and, if an answer is expected (lock-step), its ``sensor_counter``
   equals the expected sensor counter;
3. :meth:`EmulatorCore.advance` records row k (true state at t_k, ``valve_voltage_v`` as
   applied) and integrates the plant over [t_k, t_k+1] with ``rk4_hold`` under that voltage.

Hold rule: the latest valid command is held (zero-order hold); after more than
:data:`HOLD_PERIODS` consecutive periods without a valid command the valve is closed (0 V):
the command of period j is held through periods j+1..j+3 and 0 V is applied from period j+4.
Before the first valid command the valve is closed.

Authenticated streams (optional; :mod:`pneusus_hil.can.secoc`,
:mod:`plant_emulator.frame_security`): with a ``sensor_sender`` the loop sends
:meth:`EmulatorCore.authenticate_sensor` (a SensorAuthentication frame) right after each
sensor frame; with a ``command_verifier`` a
ValveCommand frame only counts once the CommandAuthentication frame after it checks out
(MAC, freshness): unauthenticated, forged and replayed commands never reach the valve or the
receive monitor, and a failed authentication frame counts as an invalid command.

The plant is a :class:`plant_emulator.stepper.PlantStepper`, the same as the offline loop's, so
the recorded series has exactly the offline loop's columns and compares one to one with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant_emulator.faults import FaultInjector, injector_for
from plant_emulator.scenario import PlantScenario
from plant_emulator.stepper import PlantStepper
from pneusus_hil.can.codec import Codec, CodecError
from pneusus_hil.can.frames import (
    AuthenticationFrame,
    CommandAuthenticationFrame,
    ControllerLayoutFrame,
    CornerLayoutFrame,
    DaemonState,
    SensorFrame,
    ValveCommandFrame,
)
from pneusus_hil.can.monitor import MonitorSettings, ReceiveCounts, ReceiveMonitor
from pneusus_hil.can.secoc import StreamSender, StreamVerifier

HOLD_PERIODS = 3
"""A valid command is held for at most this many further periods; then the valve closes."""


@dataclass(frozen=True)
class SensorNoise:
    """Optional sensor imperfections added before the wire quantisation of the codec.

    Attributes:
        height_std_m: standard deviation of white Gaussian noise on both heights (m).
        pressure_std_pa: standard deviation of white Gaussian noise on the pressure (Pa).
        height_step_m: extra quantisation step of the heights (m), 0 for none.
        pressure_step_pa: extra quantisation step of the pressure (Pa), 0 for none.
        seed: seed of the ``numpy.random.default_rng`` generator; one draw per frame.
    """

    height_std_m: float = 0.0
    pressure_std_pa: float = 0.0
    height_step_m: float = 0.0
    pressure_step_pa: float = 0.0
    seed: int = 1

    def __post_init__(self) -> None:
        for name in ("height_std_m", "pressure_std_pa", "height_step_m", "pressure_step_pa"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, not {value!r}")

    @property
    def is_active(self) -> bool:
        """True when any noise or extra quantisation is configured."""
        return any((self.height_std_m, self.pressure_std_pa, self.height_step_m,
                    self.pressure_step_pa))


class EmulatorCore:
    """Plant of ``scenario`` stepped at ``period_s`` (s), fed with valve commands.

    Args:
        scenario: plant, road, load, initial state and duration.
        period_s: control period in s (use ``1.0 / rate_hz`` to match the offline loop).
        codec: the CAN codec (default: the project DBC); gives the sensor ranges and decodes.
        noise: optional sensor noise and extra quantisation.
        duration_s: simulated time in s (default: the scenario's); the run records
            ``round(duration_s / period_s) + 1`` rows, as the offline loop.
        faults: fault injection (default: the scenario's ``faults`` schedule, if any); its
            sensor faults act in :meth:`sensor_frame`, its valve faults in :meth:`advance`,
            its bus faults are applied by the loop that sends the frames.
        sensor_sender: authenticates the sensor frames (``None``: E2E only, the default).
        command_verifier: accept only authenticated commands (``None``: E2E only).
    """

    def __init__(
        self,
        scenario: PlantScenario,
        period_s: float,
        codec: Codec | None = None,
        noise: SensorNoise | None = None,
        duration_s: float | None = None,
        faults: FaultInjector | None = None,
        sensor_sender: StreamSender | None = None,
        command_verifier: StreamVerifier | None = None,
    ) -> None:
        self.stepper = PlantStepper(scenario, period_s, duration_s)
        self.scenario = scenario
        self.period_s = period_s
        self.codec = codec if codec is not None else Codec.from_dbc()
        self.noise = noise if noise is not None else SensorNoise()
        self.faults = faults if faults is not None else injector_for(scenario.faults, self.codec)
        self._rng = np.random.default_rng(self.noise.seed)
        self.duration_s = self.stepper.duration_s
        self.step_count = self.stepper.step_count
        self.plant = self.stepper.plant
        self.monitor = ReceiveMonitor(
            self.codec, [ValveCommandFrame], MonitorSettings(control_period_s=period_s)
        )
        self.sensor_sender = sensor_sender
        self.command_verifier = command_verifier
        self._command_id = self.codec.spec(ValveCommandFrame).arbitration_id
        self._command_authentication_id = self.codec.spec(
            CommandAuthenticationFrame).arbitration_id
        self._limits = {
            name: self.codec.limits(SensorFrame, name)
            for name in ("body_height_m", "wheel_height_m", "bellow_pressure_pa")
        }
        self._ages = np.full(self.step_count, 0, dtype=int)  # touched now: RSS flat in the run
        self._pending: ValveCommandFrame | None = None
        self._held_v: float | None = None
        self._missed = 0
        self._expected_counter: int | None = None
        self.latest_command: ValveCommandFrame | None = None
        self.applied_commands = 0
        self.missed_periods = 0
        self.closed_periods = 0
        self.unanswered_commands = 0
        self.invalid_commands = 0
        self.peer_fingerprint: int | None = None
        """The controller's wire-layout fingerprint as last received (``None``: not yet)."""
        self._layout_every = max(1, round(1.0 / period_s))

    # -- state ---------------------------------------------------------------------------------

    @property
    def index(self) -> int:
        """Index k of the current period (rows recorded so far)."""
        return self.stepper.index

    @property
    def t_s(self) -> float:
        """Plant time t_k = k * period_s in s of the current state."""
        return self.stepper.t_s

    @property
    def state(self) -> tuple[float, ...]:
        """True plant state at :attr:`t_s` (the plant's ``state_names``; the paper plant's is
        m, m/s, m, m/s, Pa)."""
        return self.stepper.state

    @property
    def finished(self) -> bool:
        """True when every row is recorded or the plant diverged."""
        return self.stepper.finished

    @property
    def divergence_time_s(self) -> float | None:
        """Plant time in s at which the plant diverged (``None``: it did not)."""
        return self.stepper.divergence_time_s

    @property
    def divergence_reason(self) -> str:
        """Why the plant diverged ("" if it did not)."""
        return self.stepper.divergence_reason

    # -- sensors -------------------------------------------------------------------------------

    def sensor_frame(self) -> SensorFrame:
        """Sensor sample of the state at :attr:`t_s` (counter 0; the packer sets it).

        What the plant's sensors read (:meth:`PlantStepper.sensor_reading`: the paper plant's
        true heights and P_as, the physical corner's heights and GAUGE pressure through its
        sensor model's lag and noise), plus the configured noise and extra quantisation and
        the active sensor faults, clipped to the DBC ranges (a real sensor saturates); the
        codec quantises on the wire.
        """
        body_m, wheel_m, pressure_pa = self.stepper.sensor_reading()
        noise = self.noise
        if noise.is_active:
            draw = self._rng.standard_normal(3)
            body_m = _step(body_m + noise.height_std_m * float(draw[0]), noise.height_step_m)
            wheel_m = _step(wheel_m + noise.height_std_m * float(draw[1]), noise.height_step_m)
            pressure_pa = _step(pressure_pa + noise.pressure_std_pa * float(draw[2]),
                                noise.pressure_step_pa)
        if self.faults is not None:
            faulty = self.faults.sensor_values(
                self.t_s, SensorFrame(body_m, wheel_m, pressure_pa)
            )
            body_m, wheel_m = faulty.body_height_m, faulty.wheel_height_m
            pressure_pa = faulty.bellow_pressure_pa
        return SensorFrame(
            body_height_m=self._clip("body_height_m", body_m),
            wheel_height_m=self._clip("wheel_height_m", wheel_m),
            bellow_pressure_pa=self._clip("bellow_pressure_pa", pressure_pa),
        )

    def authenticate_sensor(self, data: bytes | bytearray) -> AuthenticationFrame | None:
        """The SensorAuthentication frame to send right after the sensor frame ``data`` (as
        packed, 8 bytes); ``None`` when sensor frames are not authenticated."""
        if self.sensor_sender is None:
            return None
        return self.sensor_sender.authenticate(data)

    def _clip(self, name: str, value: float) -> float:
        low, high = self._limits[name]
        if not math.isfinite(value):
            return 0.0
        return min(max(value, low), high)

    # -- commands ------------------------------------------------------------------------------

    def expect_answer_to(self, sensor_counter: int | None) -> None:
        """Lock-step: only a command with this ``sensor_counter`` (0..15) counts from now on.

        ``None`` accepts any valid command (real time). Setting an expectation also drops a
        pending command not yet applied (it answered an earlier frame).
        """
        if sensor_counter is not None and not 0 <= sensor_counter <= 15:
            raise ValueError(f"a sensor counter is 0..15, not {sensor_counter!r}")
        self._expected_counter = sensor_counter
        if sensor_counter is not None:
            self._pending = None

    def on_command_data(
        self, t_s: float, arbitration_id: int, data: bytes | bytearray, *,
        is_extended_id: bool = False,
    ) -> ValveCommandFrame | None:
        """Feed one received frame at monotonic time ``t_s`` (s, never decreasing).

        Returns the command if it is valid and becomes the command of the current period,
        else ``None`` (not a command, corrupted, repeated or out of order, or in lock-step an
        answer to another sensor frame). Other identifiers are ignored. With a command
        verifier a ValveCommand frame is only buffered, and the CommandAuthentication frame
        after it returns the command if it authenticates it.
        """
        if self.command_verifier is not None and not is_extended_id:
            if arbitration_id == self._command_id:
                self.command_verifier.on_data(data)  # unchecked until its authentication
                return None
            if arbitration_id == self._command_authentication_id:
                authenticated = self._authenticated_command(data)
                if authenticated is None:
                    self.invalid_commands += 1
                    return None
                arbitration_id, data = self._command_id, authenticated
        spec = self.codec.spec_for_id(arbitration_id, is_extended_id)
        if spec is not None and spec.frame_type is ControllerLayoutFrame:
            self._on_controller_layout(arbitration_id, data)
            return None
        watched = spec is not None and spec.frame_type is ValveCommandFrame
        frame = self.monitor.on_frame(t_s, arbitration_id, data, is_extended_id=is_extended_id)
        if not watched:
            return None
        if not isinstance(frame, ValveCommandFrame):
            self.invalid_commands += 1
            return None
        if self._expected_counter is not None and frame.sensor_counter != self._expected_counter:
            self.unanswered_commands += 1
            return None
        self._pending = frame
        self.latest_command = frame
        return frame

    def _on_controller_layout(self, arbitration_id: int, data: bytes | bytearray) -> None:
        try:
            frame = self.codec.decode(arbitration_id, data)
        except CodecError:
            return
        assert isinstance(frame, ControllerLayoutFrame)
        self.peer_fingerprint = frame.fingerprint

    @property
    def peer_layout_differs(self) -> bool:
        """The controller reported a wire layout other than ours (it decodes otherwise)."""
        return self.peer_fingerprint is not None and self.peer_fingerprint != self.codec.fingerprint

    def layout_frame_due(self) -> CornerLayoutFrame | None:
        """Our wire-layout fingerprint, once a second of plant time (at t = 0, 1 s, ...)."""
        if self.index % self._layout_every:
            return None
        return CornerLayoutFrame(fingerprint=self.codec.fingerprint)
    def _authenticated_command(self, data: bytes | bytearray) -> bytes | None:
        """The command frame that the CommandAuthentication frame ``data`` vouches for."""
        assert self.command_verifier is not None
        try:
            authentication = self.codec.decode(self._command_authentication_id, data)
        except CodecError:
            self.command_verifier.reject_malformed()
            return None
        assert isinstance(authentication, CommandAuthenticationFrame)
        return self.command_verifier.verify(authentication.freshness_value,
                                            authentication.authenticator)

    def on_command(self, t_s: float, frame: ValveCommandFrame) -> ValveCommandFrame | None:
        """:meth:`on_command_data` for a decoded frame (re-encoded with its own counter).

        A frame that cannot be encoded (out of range, non-finite) is invalid. With a command
        verifier a decoded frame carries no authentication and is never accepted.
        """
        spec = self.codec.spec(ValveCommandFrame)
        try:
            data = self.codec.encode(frame)
        except CodecError:
            self.invalid_commands += 1
            return None
        return self.on_command_data(t_s, spec.arbitration_id, data)

    @property
    def pending_command(self) -> ValveCommandFrame | None:
        """The valid command received for the current period, not yet applied."""
        return self._pending

    @property
    def engaged_answer_pending(self) -> bool:
        """The pending command says the daemon is ACTIVE (the end of a pre-roll)."""
        return self._pending is not None and self._pending.daemon_state == DaemonState.ACTIVE

    def discard_pending(self) -> None:
        """Forget the pending command (pre-roll: the plant stays frozen at t = 0)."""
        self._pending = None

    def monitor_counts(self) -> ReceiveCounts:
        """Receive-monitor counts of the command frame."""
        return self.monitor.counts(ValveCommandFrame)

    def next_voltage_v(self) -> float:
        """The voltage :meth:`advance` would apply now (V), without changing any state."""
        if self._pending is not None:
            return self._pending.valve_voltage_v
        if self._held_v is not None and self._missed + 1 <= HOLD_PERIODS:
            return self._held_v
        return 0.0

    # -- integration ---------------------------------------------------------------------------

    def advance(self) -> float:
        """Record row k, integrate one period under the held command; return the voltage (V)."""
        stepper = self.stepper
        if stepper.finished:
            raise RuntimeError("the run is finished; no further period to advance")
        if not stepper.check():
            return 0.0
        voltage = self.next_voltage_v()
        if self._pending is not None:
            self._held_v = voltage
            self._missed = 0
            self.applied_commands += 1
        else:
            self._missed += 1
            self.missed_periods += 1
            if self._missed > HOLD_PERIODS:
                self._held_v = None
                self.closed_periods += 1
        self._pending = None
        self._ages[stepper.index] = self._missed
        executed_v = voltage
        if self.faults is not None:  # a faulty valve executes another voltage than commanded
            executed_v = self.faults.valve_voltage_v(stepper.t_s, voltage)
        stepper.advance(voltage, executed_v)
        return voltage

    # -- results -------------------------------------------------------------------------------

    def series(self) -> dict[str, np.ndarray]:
        """Recorded true-state series, columns :data:`plant_emulator.stepper.PLANT_COLUMNS`
        and the plant's extra ones (copies, SI units)."""
        return self.stepper.series()

    def command_ages(self) -> np.ndarray:
        """Per recorded period: 0 if a fresh valid command was applied, else the number of
        consecutive periods without one (1..3: held, > 3: valve closed)."""
        return self._ages[: self.stepper.index].copy()


def _step(value: float, step: float) -> float:
    return value if step <= 0.0 else round(value / step) * step
