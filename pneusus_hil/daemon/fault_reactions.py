"""The control core's reactions to faults within a control period.

The decisions behind the list "Reactions to faults" of :mod:`pneusus_hil.daemon.core`: whether
a missing sensor frame is bridged (the hold, and beyond it the model-based bridge while
:meth:`FaultReactions.road_allows_bridging`), the soft timeout when no bridge runs, the held
measurement a bridged period runs on, the sensor readings at the edge of their DBC range and
the pressure-range guard, and the funnel supervision of the PPF-based controllers.
"""

from __future__ import annotations

import dataclasses
import math

from pneusus_hil.can.frames import DaemonState, SensorFrame
from pneusus_hil.control.base import Measurement, keep_pressure_in_band
from pneusus_hil.estimation.measurement import controller_mass_kg, measurement_from_estimate


class FaultReactions:
    """The fault-reaction part of :class:`~pneusus_hil.daemon.core.DaemonCore`, a mixin: the
    state it uses (the settings, the estimators, the counters, the held-period count, the
    last sensor frame and its time, the DBC sensor limits, the funnel-touch counts) is set
    up by the core's constructor."""

    def _may_hold(self) -> bool:
        """A missing frame may be bridged: ACTIVE, fresh inputs, fewer holds than allowed
        (``hold_missing_periods``; up to ``bridge_limit_periods`` while the road model says
        it is safe, :meth:`road_allows_bridging`)."""
        if self.state is not DaemonState.ACTIVE or self._last_frame is None:
            return False
        if self._held < self.settings.hold_missing_periods:
            return True
        return self._held < self._bridge_periods and self.road_allows_bridging()

    def road_allows_bridging(self) -> bool:
        """The road model says the prediction may bridge a longer gap: the estimator is
        settled and runs at a road no rougher than ``bridge_road_class``."""
        return (self.estimator.settled
                and self.estimator.road_intensity_m2_s <= self._bridge_intensity_m2_s)

    def _past_soft_timeout(self, t_s: float) -> bool:
        """No frame for ``sensor_timeout_periods`` and no bridge running any more: SAFE as if
        the monitor had timed out (its own timeout is the bridge's hard stop)."""
        received = self._last_received_t_s
        return (self._bridge_periods + 1 > self.settings.sensor_timeout_periods
                and received is not None and t_s - received > self._soft_timeout_s
                and self.state is not DaemonState.SAFE)

    def _held_measurement(self) -> tuple[Measurement, bool]:
        """The estimator bridges the gap (a NaN sample holds its state and accumulates the
        time, so the next frame predicts over the whole gap); heights are extrapolated."""
        assert self._last_frame is not None
        self._held += 1
        self.counters.held_periods += 1
        if self._held > self.settings.hold_missing_periods:
            self.counters.bridged_periods += 1
        estimate = self.estimator.update(math.nan, math.nan, self.period_s)
        gap_s = self._held * self.period_s
        extrapolated = dataclasses.replace(
            estimate,
            body_height_m=estimate.body_height_m + gap_s * estimate.body_velocity_m_s,
            wheel_height_m=estimate.wheel_height_m + gap_s * estimate.wheel_velocity_m_s,
        )
        measurement = measurement_from_estimate(
            extrapolated, self.static_pressure.deviation_pa, controller_mass_kg(self.estimator))
        return measurement, estimate.settled

    def _at_sensor_limit(self, frame: SensorFrame | None) -> tuple[bool, bool]:
        """(any reading, a height reading) at the edge of its DBC range: the sensor saturates
        and the value is not the true one (the emulator clips as a real sensor does).

        A saturated pressure is flagged and counted (and :meth:`guard_pressure_range` keeps
        the command from driving it further out). A saturated height is counted too and makes
        the period's inputs invalid (SAFE, valve closed): both heights are absolute, a road
        whose level leaves their range (a hill beyond 0.33 m) saturates them together, the
        estimator takes the clipped values as measurements and the controllers rode such
        hills 2.3 to 5.5 times passive's Wk (README, hills). Closed, the corner rides as
        passive until the readings are back in range; the re-engagement then restarts the
        estimator."""
        if frame is None:
            return False, False
        body_low, body_high, wheel_low, wheel_high, pressure_low, pressure_high = (
            self._sensor_limits)
        body, wheel, pressure = frame.body_height_m, frame.wheel_height_m, frame.bellow_pressure_pa
        heights = (body <= body_low or body >= body_high or wheel <= wheel_low
                   or wheel >= wheel_high)
        if heights or pressure <= pressure_low or pressure >= pressure_high:
            self.counters.range_periods += 1
            if heights:
                self.counters.height_range_periods += 1
            return True, heights
        return False, False

    def guard_pressure_range(self, frame: SensorFrame | None, requested_v: float) -> float:
        """``requested_v`` (V), or 0 V where it would vent while the bellow-pressure reading
        sits at the bottom of its DBC range or fill while it sits at the top.

        A saturated reading says only that the true pressure is at least that far out, so the
        controllers' own pressure band (``bellow_pressure_limit_pa``, which they apply to the
        value they are given) may never see the true value: on the paper plant, whose
        deviation pressure goes on below the wire's -204 kPa past that band's -350 kPa, LQR and
        sky-hook vented on at a reading of -204 kPa while the true pressure fell to -1.4 MPa
        and the corner collapsed (ISO 8608 class E at 10 m/s, a 12 cm x 3 m bump at 8 m/s).
        0 V closes the valve, the safe state; the gate's rate limit still applies to the
        step."""
        if frame is None or not requested_v:
            return requested_v
        low, high = self._sensor_limits[4:6]  # (body, wheel, pressure) x (low, high)
        # The controllers' own band rule, applied to the reading's DBC range (also the offline
        # sensor path's, pneusus_hil.sim.hil_reference).
        guarded_v = keep_pressure_in_band(requested_v, frame.bellow_pressure_pa, low, high)
        if guarded_v != requested_v:
            self.counters.range_guarded_periods += 1
        return guarded_v

    def _funnel_lost(self) -> bool:
        """The measured e1 touched the controller's funnel for ``funnel_loss_periods``."""
        touches = self.controller.funnel_touches  # 0 for a controller without a funnel
        if self.settings.funnel_loss_periods <= 0:
            return False
        self._touch_run = self._touch_run + 1 if touches > self._touches else 0
        self._touches = touches
        if self._touch_run < self.settings.funnel_loss_periods:
            return False
        self._touch_run = 0
        return True
