"""What the control core reports: status frames, fault bits and the wire-layout exchange.

Status frames follow their own absolute schedule (:meth:`StatusReporting.status_frames`): the
status and adaptation frames at every status period, the receive and authentication
diagnostics at the DBC period of the diagnostics frame, and once a second our wire-layout
fingerprint. The corner's fingerprint is received here too: a corner that reports another
layout decodes the frames otherwise, so its sensor frames count as invalid.
"""

from __future__ import annotations

import math

from pneusus_hil.can.codec import CodecError
from pneusus_hil.can.frames import (
    SWITCH_COUNT_MODULO,
    AdaptationFrame,
    ControllerLayoutFrame,
    CornerLayoutFrame,
    FaultFlag,
    Frame,
    StatusFrame,
    saturate_count,
)


class StatusReporting:
    """The reporting part of :class:`~pneusus_hil.daemon.core.DaemonCore`, a mixin: the state
    it uses (the codec, the counters, the last output and voltage, the fault flags, the
    status schedule, the peer's fingerprint) is set up by the core's constructor."""

    @property
    def peer_layout_differs(self) -> bool:
        """The corner reported a wire layout other than ours: it decodes the frames otherwise,
        so its sensor frames count as invalid (SAFE) until it reports ours."""
        return self.peer_fingerprint is not None and self.peer_fingerprint != self.codec.fingerprint

    def _on_corner_layout(self, data: bytes) -> None:
        try:
            frame = self.codec.decode(self._corner_layout_id, data)
        except CodecError:
            return
        assert isinstance(frame, CornerLayoutFrame)
        self.peer_fingerprint = frame.fingerprint

    def _fault_flags(self, machine_flags: FaultFlag, saturated: bool) -> FaultFlag:
        flags = machine_flags
        if saturated or abs(self.last_voltage_v) >= self.settings.safety.voltage_limit_v:
            flags |= FaultFlag.VALVE_SATURATED
        if self.counters.overruns:
            flags |= FaultFlag.LOOP_OVERRUN
        if self.degraded:
            flags |= FaultFlag.INTERNAL
        return flags

    def status_frames(self) -> list[Frame]:
        """Status, adaptation and receive-diagnostics frames for the current state, and once
        a second our wire-layout fingerprint."""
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
        self._status_count += 1
        layout: list[Frame] = []
        if self._status_count % self._layout_every == 1 or self._layout_every == 1:
            layout = [ControllerLayoutFrame(fingerprint=self.codec.fingerprint)]
        diagnostics: list[Frame] = []
        if self._status_count % self._diagnostics_every == 1 or self._diagnostics_every == 1:
            diagnostics = [
                (self.monitor.counts() + self.request_receive_counts).diagnostics_frame(),
                self.authentication_diagnostics(),
            ]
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
                controller=self.selection,
                switch_count=self.counters.controller_switches % SWITCH_COUNT_MODULO,
            ),
            *diagnostics,
            *layout,
        ]


def _clip(value: float, low: float, high: float) -> float:
    """Clamp a telemetry value into its DBC range; non-finite becomes 0."""
    if not math.isfinite(value):
        return 0.0
    return min(max(value, low), high)
