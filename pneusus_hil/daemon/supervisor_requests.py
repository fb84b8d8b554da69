"""Supervisor requests and controller switches of the control core.

Supervisor requests are authenticated (:mod:`pneusus_hil.can.secoc`, truncated CMAC and
freshness): only an accepted request changes the enable request, which falls back to disabled
3 request periods (0.3 s) after the last accepted one; without a verifier (no key) every request
is rejected and counted. An accepted request also selects the controller, switched to at the
next period boundary. :meth:`SupervisorRequests.authentication_diagnostics` reports what was
rejected.
"""

from __future__ import annotations

from pneusus_hil.can.codec import CodecError
from pneusus_hil.can.frames import (
    AuthenticationDiagnosticsFrame,
    ControllerSelection,
    SupervisorRequest,
)
from pneusus_hil.can.monitor import ReceiveCounts
from pneusus_hil.can.secoc import Verdict


class SupervisorRequests:
    """The supervisor-request part of :class:`~pneusus_hil.daemon.core.DaemonCore`, a mixin:
    the state it uses (``verifier``, ``persist_freshness``, ``enable_requested``, the request
    time and timeout, the pending selection, the controllers, the counters) is set up by the
    core's constructor."""

    def _switch_if_requested(self) -> bool:
        """At a period boundary: make the controller an accepted request selected the one
        that runs; True when it changed. Its start follows in the same period (an engagement
        or, while ACTIVE, a bumpless start)."""
        selection = self._pending_selection
        self._pending_selection = None
        if selection is None or selection is self.selection:
            return False
        self.selection = selection
        self.controller = self.controllers[selection]
        self.counters.controller_switches += 1
        return True

    def _on_request(self, t_s: float, data: bytes) -> None:
        """Length, E2E CRC and ranges (codec), then MAC and freshness (verifier), then the
        controller it names.

        The E2E counter is not checked: the freshness value is a stronger replay check, and a
        forged frame with a correct CRC must not move any receive state. A controller code
        the DBC does not define decodes (instead of failing the range check) so that the
        request is authenticated before it is refused: an authentic, fresh request naming an
        unknown or not switchable controller changes nothing and is counted in
        ``requests_unknown_controller``. Only an accepted request changes ``enable_requested``
        and selects the controller: one other than the running one is switched to at the
        next period boundary (:meth:`_switch_if_requested`), bumplessly, and acknowledged in
        the adaptation frame.
        """
        try:
            request = self.codec.decode(self._request_id, data, allow_undefined_choices=True)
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
        if self.persist_freshness is not None and not self.persist_freshness(
                self.verifier.latest_freshness_value):
            self.counters.requests_unpersisted += 1
            return
        controller = request.controller
        runnable = isinstance(controller, ControllerSelection) and (
            controller in self.switchable or controller is self.selection)
        if not runnable:
            self.counters.requests_unknown_controller += 1
            return
        self.counters.requests_accepted += 1
        self.enable_requested = request.enable_requested
        self._request_t_s = t_s
        self._pending_selection = controller

    def _request_enables(self, t_s: float) -> bool:
        """The latest accepted request asks for ACTIVE and is at most 3 periods old."""
        return self.enable_requested and not self._request_timed_out(t_s)

    def _request_timed_out(self, t_s: float) -> bool:
        return self._request_t_s is None or t_s - self._request_t_s > self.request_timeout_s

    def authentication_diagnostics(self) -> AuthenticationDiagnosticsFrame:
        """The rejected supervisor requests and sensor authentication frames so far."""
        counters = self.counters
        sensor_rejected = 0
        if self.sensor_verifier is not None:
            counts = self.sensor_verifier.counts
            sensor_rejected = counts.forged + counts.stale + counts.unpersisted
        return AuthenticationDiagnosticsFrame.from_totals(
            forged=counters.requests_forged, stale=counters.requests_stale,
            unknown_controller=counters.requests_unknown_controller,
            unauthenticated=counters.requests_unauthenticated,
            unpersisted=counters.requests_unpersisted, sensor_rejected=sensor_rejected,
        )
