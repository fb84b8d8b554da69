"""The interface every controller implements, and the measurement it is stepped with.

A controller is a small stateful object: ``reset()`` puts it back to its initial state and
``step(t_s, measurement)`` advances it by one control period. It never reads a clock, sleeps,
logs or touches a bus; time since engagement is passed in. The same object runs offline and in
the daemon.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol


@dataclass(frozen=True)
class Measurement:
    """What the controller is told about the plant at one sample, all SI.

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


@dataclass(frozen=True)
class ControlOutput:
    """Result of one controller step.

    Attributes:
        valve_voltage_v: the saturated valve command u in V, always finite and within +-u_B.
        signals: internal signals for telemetry and figures (names carry their units), for
            example ``tracking_error_m``, ``funnel_upper_m``, ``nussbaum_zeta``, ``theta``.
        valid: False when the controller's own computation became non-finite or overflowed
            (divergence); the voltage is then the safe 0 V and the caller must stop using it.
    """

    valve_voltage_v: float
    signals: dict[str, float] = field(default_factory=dict)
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

    def reset(self) -> None:
        """Return to the initial state (time since engagement restarts at zero)."""
        ...

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """Advance one period; ``t_s`` is the time since engagement in seconds."""
        ...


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
    """(x1, x2, x3, x4, x5) of the paper from a measurement (m, m/s, m, m/s, m/s^2)."""
    return (
        measurement.body_height_m,
        measurement.body_velocity_m_s,
        measurement.wheel_height_m,
        measurement.wheel_velocity_m_s,
        x5_from_measurement(measurement, nominal_mass_kg, area_m2),
    )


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


def keep_pressure_in_band(voltage_v: float, pressure_pa: float, limit_pa: float) -> float:
    """The valve command (V), set to 0 V where it would push the bellow pressure deviation
    further outside [-limit_pa, +limit_pa] (no venting below -limit, no filling above +limit).

    A departure from the paper, for every active controller. The plant's air spring acts on the
    pressure *deviation* from static (eq. 8 with the gauge P_as), so far below static its
    stiffness turns negative and a compressed bellow collapses (README, open problems). On ISO
    8608 class D at 30 m/s backstepping (1 kHz) and the proposed controller (200 Hz) drove the
    deviation to -0.6 MPa and diverged; with the band at +-350 kPa (30 % of the static gauge
    pressure m g / A = 1.15 MPa) neither does. No paper-scenario run reaches the band
    (|P_as| <= 323 kPa, backstepping at 200 Hz), so the paper table is unchanged.
    """
    venting_below = pressure_pa < -limit_pa and voltage_v < 0.0
    filling_above = pressure_pa > limit_pa and voltage_v > 0.0
    if venting_below or filling_above:
        return 0.0
    return voltage_v
