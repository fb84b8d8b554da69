"""The daemon's I/O that fails soft: a bus that is reopened when lost, a recording and a
freshness store that degrade instead of crashing the control loop.

Each wrapper turns the failures of one resource into a state the loop can act on and one line
for the log (``report``), never an exception out of the loop:

* :class:`BusLink`: ``recv``/``send`` never raise. A receive error, or ten send errors in a row,
  mean the bus (or the loopback broker) is lost: it is shut down and reopened with back-off
  (0.1 s doubling to 2 s) while the daemon is SAFE (no sensor frames: the watchdog took it
  there). A reconnection is counted and reported.
* :class:`SafeRecording`: a failed write (a full disk) stops the recording, cuts the candump log
  back to its last complete line and reports it; the daemon keeps controlling.
* :class:`FreshnessPersistence`: stores the freshness value of every accepted supervisor
  request. While the store cannot be written the daemon refuses requests (a request it could not
  persist could be replayed after a restart), so without auto-engage it falls back to STANDBY
  (valve at 0 V) within the request timeout; it accepts them again once the store is writable.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import can

from pneusus_hil.can.recording import FrameRecorder
from pneusus_hil.can.transport import TransportConfig, open_bus_within
from pneusus_hil.daemon.authentication import FreshnessStore

Report = Callable[[str], None]

FIRST_RETRY_S = 0.1
LONGEST_RETRY_S = 2.0
SEND_FAILURES_TO_LOSE = 10
RECONNECT_TIMEOUT_S = 1.0


def _reason(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


class BusLink:
    """The daemon's bus, reopened with back-off after it is lost (see the module docstring).

    Args:
        bus: the bus opened at start (the first connection is the caller's, with its timeout).
        config: how to reopen it.
        report: where the one-line reports go.
        stop_requested: checked while reconnecting, so a signal is honoured.
        clock: monotonic clock in s.
    """

    def __init__(self, bus: can.BusABC, config: TransportConfig, report: Report,
                 stop_requested: Callable[[], bool], clock: Callable[[], float]) -> None:
        self.bus: can.BusABC | None = bus
        self.config = config
        self._report = report
        self._stop_requested = stop_requested
        self._clock = clock
        self.errors = 0
        self.losses = 0
        """Times the bus was lost (the loop goes SAFE on each)."""
        self.reconnects = 0
        self._send_failures = 0
        self._retry_s = FIRST_RETRY_S
        self._next_attempt_s = 0.0
        self._lost_at_s: float | None = None

    @property
    def connected(self) -> bool:
        """The bus is open."""
        return self.bus is not None

    def recv(self, timeout_s: float) -> can.Message | None:
        """One frame, or ``None`` after ``timeout_s`` s or while the bus is lost."""
        if self.bus is None:
            self._reconnect_if_due()
            if self.bus is None:
                time.sleep(max(0.0, min(timeout_s, self._next_attempt_s - self._clock())))
                return None
        try:
            return self.bus.recv(timeout=timeout_s)
        except Exception as error:  # python-can, the websocket of the broker, the OS
            self._lose(error)
            return None

    def send(self, message: can.Message) -> bool:
        """Send ``message``; False if it could not be sent (counted)."""
        if self.bus is None:
            return False
        try:
            self.bus.send(message)
        except Exception as error:
            self.errors += 1
            self._send_failures += 1
            if self._send_failures >= SEND_FAILURES_TO_LOSE:
                self._lose(error)
            return False
        self._send_failures = 0
        return True

    def close(self, report_failure: bool = True) -> None:
        """Shut the bus down; a bus that is already gone cannot close its connection, which is
        then reported (unless ``report_failure`` is False) and not tried again."""
        bus, self.bus = self.bus, None
        if bus is None:
            return
        try:
            bus.shutdown()
        except Exception as error:
            if report_failure:
                self._report(f"closing the bus failed ({_reason(error)})")
            # The interface's own shutdown failed half-way: mark the bus shut down so that
            # python-can does not retry (and print a traceback) when the object is collected.
            can.BusABC.shutdown(bus)

    def _lose(self, error: BaseException) -> None:
        self.errors += 1
        self.losses += 1
        self._report(f"bus {self.config.description} lost ({_reason(error)}): SAFE, "
                     "reconnecting")
        self.close(report_failure=False)
        self._lost_at_s = self._clock()
        self._retry_s = FIRST_RETRY_S
        self._next_attempt_s = self._lost_at_s + self._retry_s

    def _reconnect_if_due(self) -> None:
        now_s = self._clock()
        if now_s < self._next_attempt_s or self._stop_requested():
            return
        try:
            self.bus = open_bus_within(self.config, RECONNECT_TIMEOUT_S, self._stop_requested)
        except Exception:
            self._retry_s = min(2.0 * self._retry_s, LONGEST_RETRY_S)
            self._next_attempt_s = self._clock() + self._retry_s
            return
        self.reconnects += 1
        self._send_failures = 0
        down_s = self._clock() - (self._lost_at_s or now_s)
        self._report(f"bus {self.config.description} back after {down_s:.1f} s")


class SafeRecording:
    """The candump/BLF recording of the bus, stopped (not crashed) by a failed write."""

    def __init__(self, recorder: FrameRecorder | None, report: Report) -> None:
        self.recorder = recorder
        self._report = report
        self.failed = False

    def record(self, message: can.Message, t_s: float) -> None:
        """Write one frame with the time ``t_s`` (s)."""
        if self.recorder is None:
            return
        try:
            self.recorder.record(message, t_s)
        except Exception as error:
            self._stop(error)

    def close(self) -> None:
        """Flush and close; a failure here too ends at a line boundary."""
        if self.recorder is None:
            return
        try:
            self.recorder.close()
        except Exception as error:
            self._stop(error)
        self.recorder = None

    def _stop(self, error: BaseException) -> None:
        recorder, self.recorder = self.recorder, None
        if recorder is None:
            return
        recorder.abandon()
        self.failed = True
        paths = ", ".join(str(path) for path in recorder.paths)
        self._report(f"recording stopped after {recorder.frame_count} frames: {paths}: "
                     f"{_reason(error)}; the log ends at its last complete line, the daemon "
                     "keeps controlling")


class FreshnessPersistence:
    """Stores accepted freshness values; reports when the store fails and when it is back."""

    def __init__(self, store: FreshnessStore, report: Report) -> None:
        self.store = store
        self._report = report
        self.failing = False

    @property
    def path(self) -> Path:
        """The freshness file."""
        return self.store.path

    def __call__(self, value: int) -> bool:
        """Store ``value``; False (and the request is refused) if the store cannot be written."""
        try:
            self.store.save(value)
        except Exception as error:
            if not self.failing:
                self._report(f"freshness store {self.store.path} not writable ({_reason(error)})"
                             ": supervisor requests are refused until it is")
            self.failing = True
            return False
        if self.failing:
            self._report(f"freshness store {self.store.path} writable again: requests accepted")
            self.failing = False
        return True
