"""The interface every controller implements, and the measurement it is stepped with.

A controller is a small stateful object: ``reset()`` puts it back to its initial state and
``step(t_s, measurement)`` advances it by one control period. It never reads a clock, sleeps,
logs or touches a bus; time since engagement is passed in. The same object runs offline and in
the daemon.

Two ways to (re)start a controller:

* ``reset()``: the initial state of the design, for a run that starts from the scenario's
  initial state (the offline loop; the paper table).
* ``reset(initial_measurement, initial_command_v, command_rate_limit_v_s)``: a **bumpless**
  (warm) start, for an engagement on a plant that is already moving: the daemon's first
  engagement, SAFE -> STANDBY -> ACTIVE, a controller switch. The controller starts from the
  measured state and from what it knew before, each block as its module says: command filters
  restart on the present virtual controls, a funnel continues its plan and widens around the
  present error if needed, the adaptive parameters (theta, zeta) are kept while they are valid,
  a road-following reference restarts on the present wheel height (or with ``start =
  "body"`` on the body's height and velocity), compensating signals
  restart at zero. Its command continues from ``initial_command_v``, the valve voltage last
  applied: the first command lies within one rate-limited step (``command_rate_limit_v_s``
  times the period) of it, and while the law's command is further away the command moves
  towards it by that step per period (:class:`CommandTransfer`), so the safety gate's rate
  limiter never has to cut a command and the controller's view of its command is the applied
  one. With the measured state equal to the scenario's initial state, the voltage 0 V and the
  law's first command within one step of it, a bumpless start is exactly ``reset()``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, NamedTuple, Protocol

from mypy_extensions import mypyc_attr

if TYPE_CHECKING:
    from pneusus_hil.control.parameters import NominalModel

DEFAULT_COMMAND_RATE_LIMIT_V_S = 5000.0
"""The rate limit a bumpless start keeps to when the caller names none: the daemon's safety
gate default (``pneusus_hil.daemon.safety_gate``), V/s."""

NO_SIGNALS: Mapping[str, float] = MappingProxyType({})
"""The signals of an output that carries none (read-only, shared)."""


_new_tuple = tuple.__new__


class Measurement(NamedTuple):
    """What the controller is told about the plant at one sample, all SI.

    Immutable (a named tuple: the loop builds one a period, and a tuple is about twice as cheap
    to build as a frozen dataclass; change a field with ``_replace``).

    Attributes:
        body_height_m: z_s = x1, body displacement from its rest position.
        body_velocity_m_s: z_s' = x2 (measured or estimated).
        wheel_height_m: z_u = x3.
        wheel_velocity_m_s: z_u' = x4 (measured or estimated).
        bellow_pressure_pa: P_as, bellow pressure deviation from the static pressure.
        sprung_mass_kg: the sprung mass if the measurement path knows it (offline full-state
            runs pass the plant's m_s(t), as the paper does); ``None`` makes the controller use
            its nominal mass to form x5 = A_as P_as / m_s.
    """

    body_height_m: float
    body_velocity_m_s: float
    wheel_height_m: float
    wheel_velocity_m_s: float
    bellow_pressure_pa: float
    sprung_mass_kg: float | None = None


class ControlOutput(NamedTuple):
    """Result of one controller step.

    Immutable (a named tuple, as :class:`~pneusus_hil.control.funnel.FunnelPoint`: every
    controller makes one a period, and a tuple is about twice as cheap to build as a frozen
    dataclass; change a field with ``_replace``).

    Attributes:
        valve_voltage_v: the saturated valve command u in V, always finite and within +-u_B.
        signals: internal signals for telemetry and figures (names carry their units), for
            example ``tracking_error_m``, ``funnel_upper_m``, ``nussbaum_zeta``, ``theta``.
        valid: False when the controller's own computation became non-finite or overflowed
            (divergence); the voltage is then the safe 0 V and the caller must stop using it.
    """

    valve_voltage_v: float
    signals: Mapping[str, float] = NO_SIGNALS
    valid: bool = True


class Controller(Protocol):
    """A discrete-time suspension controller stepped at a fixed period.

    Attributes:
        name: the registry name.
        period_s: the control period in s.
        signal_names: the keys of every ``ControlOutput.signals`` this controller returns.
        funnel_touches: samples since ``reset`` in which e1 was on or outside the controller's
            own funnel (0 for a controller without one); the daemon supervises it.
        funnel_replans: times the controller's funnel re-planned since ``reset`` (0 without a
            re-planning funnel).
    """

    name: str
    period_s: float
    signal_names: tuple[str, ...]
    funnel_touches: int
    funnel_replans: int

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """Restart; the time since engagement restarts at zero.

        Without ``initial_measurement``: the design's initial state. With it: a bumpless start
        from the measured state, the command continuing from ``initial_command_v`` (V, the
        voltage last applied) at most ``command_rate_limit_v_s`` (V/s) times the period per
        step (module docstring)."""
        ...

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """Advance one period; ``t_s`` is the time since engagement in seconds."""
        ...


def control_output(voltage_v: float, signals: Mapping[str, float]) -> ControlOutput:
    """``ControlOutput(voltage_v, signals)`` (valid) without the named tuple's Python-level
    ``__new__``: every controller makes one a period."""
    return _new_tuple(ControlOutput, (voltage_v, signals, True))


def x5_from_measurement(measurement: Measurement, nominal_mass_kg: float, area_m2: float) -> float:
    """x5 = A_as P_as / m_s in m/s^2, with the measured mass if known, else the nominal one."""
    mass_kg = measurement.sprung_mass_kg or nominal_mass_kg
    return area_m2 * measurement.bellow_pressure_pa / mass_kg


def diverged_output(signal_names: tuple[str, ...]) -> ControlOutput:
    """The output of a controller whose computation failed: 0 V, NaN signals, ``valid=False``."""
    return ControlOutput(0.0, dict.fromkeys(signal_names, float("nan")), valid=False)


def measured_states(
    measurement: Measurement, nominal_mass_kg: float, area_m2: float
) -> tuple[float, float, float, float, float]:
    """(x1, x2, x3, x4, x5) of the paper from a measurement (m, m/s, m, m/s, m/s^2); x5 as
    :func:`x5_from_measurement` (written out: every controller calls this once a period)."""
    mass_kg = measurement.sprung_mass_kg or nominal_mass_kg
    return (
        measurement.body_height_m,
        measurement.body_velocity_m_s,
        measurement.wheel_height_m,
        measurement.wheel_velocity_m_s,
        area_m2 * measurement.bellow_pressure_pa / mass_kg,
    )


@mypyc_attr(allow_interpreted_subclasses=True)  # a base for other paths and laws
class GuardedStep:
    """Mixin: ``step`` runs the subclass' ``_step`` and turns an overflow or a math domain
    error (a diverging controller) into :func:`diverged_output` instead of raising.

    Its class attributes are the protocol's defaults for a controller without a funnel:
    no touches, no re-plans."""

    signal_names: tuple[str, ...] = ()
    funnel_touches: int = 0
    funnel_replans: int = 0

    def _step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        raise NotImplementedError

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """One control period; ``t_s`` is the time since engagement in s."""
        try:
            return self._step(t_s, measurement)
        except (ArithmeticError, ValueError):
            return diverged_output(self.signal_names)


class CommandTransfer:
    """The command of a bumpless start: it continues from the voltage last applied.

    After :meth:`start` the command moves from that voltage towards the law's command by at
    most ``step_v`` per period; the first period in which the law's command is within reach
    ends the transfer, and from then on the law's command passes unchanged. Without a start
    (or after :meth:`stop`) it never changes a command. At the gate's rate limit (500 Hz:
    10 V per period) a law that starts within one step of the applied voltage is never
    touched, so a start at rest with 0 V applied is exactly the law.
    """

    def __init__(self) -> None:
        self.active = False
        self.command_v = 0.0
        self.step_v = math.inf

    def start(self, command_v: float, rate_limit_v_s: float, period_s: float) -> None:
        """Continue from ``command_v`` (V) at ``rate_limit_v_s`` (V/s) per ``period_s`` (s)."""
        if not (math.isfinite(command_v) and rate_limit_v_s > 0.0 and period_s > 0.0):
            raise ValueError(
                "a bumpless start needs a finite command and a positive rate limit and period, "
                f"not {command_v!r} V, {rate_limit_v_s!r} V/s, {period_s!r} s"
            )
        self.command_v = command_v
        self.step_v = rate_limit_v_s * period_s
        self.active = True

    def stop(self) -> None:
        """No transfer: commands pass unchanged (a plain reset)."""
        self.active = False
        self.command_v = 0.0
        self.step_v = math.inf

    def apply(self, law_v: float) -> float:
        """The command to send for the law's command ``law_v`` (V)."""
        if not self.active:
            return law_v
        low, high = self.command_v - self.step_v, self.command_v + self.step_v
        command_v = min(max(law_v, low), high)
        if command_v == law_v:
            self.active = False
        self.command_v = command_v
        return command_v


class Restartable(Protocol):
    """What a bumpless start restarts besides the command: a reference (or any block with both
    restarts)."""

    def reset(self) -> None:
        """Forget everything."""
        ...

    def warm_reset(self) -> None:
        """Restart on the present input, keeping what stays valid."""
        ...


def restart_reference_and_command(
    reference: Restartable, transfer: CommandTransfer, initial_measurement: Measurement | None,
    initial_command_v: float, command_rate_limit_v_s: float, period_s: float,
) -> None:
    """The part of ``reset`` every controller shares: without ``initial_measurement`` a plain
    restart (the reference from scratch, commands unchanged); with it a bumpless start (the
    reference warm, the command continuing from ``initial_command_v`` V at
    ``command_rate_limit_v_s`` V/s over periods of ``period_s`` s)."""
    if initial_measurement is None:
        reference.reset()
        transfer.stop()
    else:
        reference.warm_reset()
        transfer.start(initial_command_v, command_rate_limit_v_s, period_s)


def adaptive_value_or(value: float, initial: float, low: float = -math.inf,
                      high: float = math.inf) -> float:
    """An adaptive parameter kept over a bumpless start while it is valid (finite and within
    [low, high]), else its initial value."""
    return value if math.isfinite(value) and low <= value <= high else initial


def keep_pressure_in_band(
    voltage_v: float, pressure_pa: float, low_pa: float, high_pa: float
) -> float:
    """The valve command (V), set to 0 V where it would push the bellow pressure deviation
    out of [low_pa, high_pa] from its edge or further out (no venting at or below low_pa, no
    filling at or above high_pa, as the daemon's range guard does at a saturated reading;
    :meth:`~pneusus_hil.control.parameters.NominalModel.pressure_band_pa`).

    A departure from the paper, for every active controller. The plant's air spring acts on the
    pressure *deviation* from static (eq. 8 with the gauge P_as), so far below static its
    stiffness turns negative and a compressed bellow collapses (README, open problems). On ISO
    8608 class D at 30 m/s backstepping (1 kHz) and the proposed controller (200 Hz) drove the
    deviation to -0.6 MPa and diverged; with the band at +-350 kPa (30 % of the static gauge
    pressure m g / A = 1.15 MPa) neither does. No paper-scenario run reaches the band
    (|P_as| <= 323 kPa, backstepping at 200 Hz), so the paper table is unchanged.
    ``proposed_road`` raises the floor to the pressure sensor's range (its
    ``pressure_floor_pa``).
    """
    venting_below = pressure_pa <= low_pa and voltage_v < 0.0
    filling_above = pressure_pa >= high_pa and voltage_v > 0.0
    if venting_below or filling_above:
        return 0.0
    return voltage_v


class PressureGuard:
    """What every active controller does to its saturated command before it applies it: the
    pressure band (:func:`keep_pressure_in_band`) and, a departure from the paper, the
    *collapse floor* (:meth:`~pneusus_hil.control.parameters.NominalModel.collapse_floor_pa`):

    * no venting at or below the pressure from which the design model's suspension would lose
      its stiffness if the present compression rate went on for ``horizon_s``;
    * where it has lost it already (the floor of the present height, no look-ahead), the valve
      fills at ``recovery_v`` whatever the law asks: holding the valve shut does not stop a
      collapse that compression alone drives. The road-ready controllers (proposed_road,
      sky-hook, LQR) have this recovery; the paper's laws (backstepping, PPF, CFC, proposed)
      do not: they hold x_d = 0 through an 8 cm bump far below static pressure, past the
      present height's floor without collapsing, and the recovery's filling there cost them
      up to 18 points on the built-in suite's 8 cm bumps (backstepping -31 -> -13 %, proposed
      -36 -> -20 % on average).

    Why: the model's air spring acts on the pressure deviation from static, so below static
    its stiffness gamma P A / h is negative, and compression makes P more negative still (P
    h^gamma constant). A controller that vents while the wheel drives the bellow in can take
    the corner past the point where nothing stops it: measured on the paper plant on ISO 8608
    classes D and E (``scenarios/sweep-rough-roads.toml``: 5-40 m/s, 380-850 kg, a valve
    0.4-2x, k_a 1.5-6 kN/m; README, "Off the suite"), proposed_road collapsed the corner on 3
    of 60 runs at 500 Hz (vented to -227 kPa at 7.9 cm of bellow while compressing at
    1.2 m/s, then the pressure fell to -2.9 MPa by compression alone), LQR on 4, CFC on 3,
    sky-hook on 1, passive on none; through the sensor path 7, 8, 1 and 1. With the floor's
    50 ms look-ahead (30 ms left one) full state 0, 1, 0, 0 and through the sensor path 1, 2,
    0, 1, all on the roughest sample (class E at 38 m/s with 755 kg), where the valve was shut
    at -71 kPa and 12 cm of bellow and the wheel went on 12 cm further; with the recovery no
    run of the 600 collapses. At rest the floor is about -440 kPa, below the +-350 kPa band, and
    the present height's floor is reached only in a collapse: on the suites the guard changed
    4 of 200 proposed_road runs and 7 of 200 LQR runs, by at most 2.7 points.

    Args:
        nominal: the design model (its pressure band and collapse floor).
        horizon_s: the collapse floor's look-ahead in s (0: the present height only).
        recovery_v: the command (V) where the present height's floor is passed (the
            controller's saturation bound), or None: no recovery.
    """

    def __init__(
        self, nominal: NominalModel, horizon_s: float, recovery_v: float | None = None
    ) -> None:
        self.nominal = nominal
        self.horizon_s = horizon_s
        self.recovery_v = recovery_v
        self.low_pa, self.high_pa = nominal.pressure_band_pa()

    def apply(self, voltage_v: float, measurement: Measurement) -> float:
        """``voltage_v`` (V); ``recovery_v`` (if any) below the present height's floor; 0 V
        where it would vent at or below the look-ahead floor; then the band
        (:func:`keep_pressure_in_band`). The present height's floor never lies above the
        look-ahead floor (compression only shrinks h_c), so one floor is evaluated a period,
        and only below static pressure; the second only where the first is passed."""
        pressure_pa = measurement.bellow_pressure_pa
        recovery_v = self.recovery_v
        if pressure_pa < 0.0 and (voltage_v < 0.0 or recovery_v is not None):
            x1, x2 = measurement.body_height_m, measurement.body_velocity_m_s
            x3, x4 = measurement.wheel_height_m, measurement.wheel_velocity_m_s
            floor = self.nominal.collapse_floor_pa
            if pressure_pa <= floor(x1, x2, x3, x4, self.horizon_s):
                if recovery_v is not None and pressure_pa <= floor(x1, x2, x3, x4, 0.0):
                    return recovery_v  # unstable already: only air can stop the collapse
                if voltage_v < 0.0:
                    return 0.0
        # keep_pressure_in_band written out (every active controller passes here each period)
        if voltage_v < 0.0:
            return 0.0 if pressure_pa <= self.low_pa else voltage_v
        if voltage_v > 0.0 and pressure_pa >= self.high_pa:
            return 0.0
        return voltage_v
