"""Bus load of the CAN matrix: worst-case frame bits with bit stuffing, rates and shares.

Classic CAN frame length (Davis, Burns, Bril, Lukkien 2007), ``n`` data bytes, ``g`` = 34 control
bits subject to stuffing for an 11-bit identifier (54 for 29 bits):

* nominal bits = g + 8 n + 13 (incl. the 3-bit interframe space): 111 for n = 8;
* worst-case stuff bits = floor((g + 8 n - 1) / 4): 24 for n = 8, so 135 bits in all.

Frames that follow the control rate are counted once per control period; every other periodic
frame at its ``GenMsgCycleTime``. Event-driven frames (no cycle time) are listed without load.

The optional SecOC authentication frames (``SensorAuthentication``, ``CommandAuthentication``:
:mod:`pneusus_hil.can.secoc`) count only for the streams that are authenticated: the default
configuration is without them, and the report adds the load of every combination.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass

from pneusus_hil.can.codec import MessageSpec

DEFAULT_CONTROL_RATE_HZ = 500.0
CONFIGURED_CONTROL_RATES_HZ: tuple[float, ...] = (200.0, 500.0, 1000.0)
REPORT_BITRATES_BIT_S: tuple[int, ...] = (500_000, 1_000_000)
LOAD_LIMIT = 0.5
"""Design limit of the bus load (latency of low-priority identifiers grows sharply above 70 %)."""


def frame_bits(length_bytes: int, *, extended_id: bool = False, worst_case: bool = True) -> int:
    """Bits on the wire of one classic CAN data frame, incl. the interframe space."""
    if not 0 <= length_bytes <= 8:
        raise ValueError(f"a classic CAN frame has 0..8 data bytes, got {length_bytes}")
    stuffable = 54 if extended_id else 34
    nominal = stuffable + 8 * length_bytes + 13
    if not worst_case:
        return nominal
    return nominal + (stuffable + 8 * length_bytes - 1) // 4


@dataclass(frozen=True)
class FrameLoad:
    """Load of one message."""

    name: str
    arbitration_id: int
    length_bytes: int
    e2e_protected: bool
    follows_control_rate: bool
    nominal_bits: int
    worst_case_bits: int
    period_s: float | None
    """``None`` for event-driven frames."""
    authenticates: str | None = None
    """For an optional authentication frame: the name of the frame it authenticates."""

    @property
    def rate_hz(self) -> float:
        """Frames per second (0 for event-driven frames)."""
        return 0.0 if self.period_s is None else 1.0 / self.period_s

    @property
    def bits_per_s(self) -> float:
        """Worst-case bits per second."""
        return self.worst_case_bits * self.rate_hz

    def share(self, bitrate_bit_s: float) -> float:
        """Fraction of the bus at ``bitrate_bit_s``."""
        return self.bits_per_s / bitrate_bit_s


@dataclass(frozen=True)
class BusBudget:
    """Worst-case load of every frame at one control rate."""

    control_rate_hz: float
    frames: tuple[FrameLoad, ...]

    @property
    def total_bits_per_s(self) -> float:
        """Worst-case bits per second of all frames."""
        return sum(frame.bits_per_s for frame in self.frames)

    def load(self, bitrate_bit_s: float) -> float:
        """Total load as a fraction of ``bitrate_bit_s``."""
        return self.total_bits_per_s / bitrate_bit_s

    def max_control_rate_hz(self, bitrate_bit_s: float, load_limit: float = LOAD_LIMIT) -> int:
        """Highest whole control rate (Hz) that keeps the load at or under ``load_limit``."""
        fixed = sum(f.bits_per_s for f in self.frames if not f.follows_control_rate)
        per_period = sum(f.worst_case_bits for f in self.frames if f.follows_control_rate)
        if per_period == 0:
            raise ValueError("no frame follows the control rate")
        return max(0, math.floor((load_limit * bitrate_bit_s - fixed) / per_period))


def budget(specs: Iterable[MessageSpec],
           control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ,
           authenticated: Iterable[type] = ()) -> BusBudget:
    """The worst-case budget of ``specs`` with control-rate frames at ``control_rate_hz``.

    ``authenticated``: the frame types whose stream is authenticated; their authentication
    frames count, every other authentication frame is left out (default: none, the default
    configuration).
    """
    if not control_rate_hz > 0:
        raise ValueError(f"the control rate must be positive, got {control_rate_hz}")
    specs = tuple(specs)
    names = {spec.frame_type: spec.name for spec in specs}
    secured = set(authenticated)
    frames = []
    for spec in specs:
        if spec.authenticates is not None and spec.authenticates not in secured:
            continue
        period_s = 1.0 / control_rate_hz if spec.follows_control_rate else spec.cycle_time_s
        frames.append(FrameLoad(
            name=spec.name,
            arbitration_id=spec.arbitration_id,
            length_bytes=spec.length_bytes,
            e2e_protected=spec.e2e is not None,
            follows_control_rate=spec.follows_control_rate,
            nominal_bits=frame_bits(spec.length_bytes, extended_id=spec.is_extended_id,
                                    worst_case=False),
            worst_case_bits=frame_bits(spec.length_bytes, extended_id=spec.is_extended_id),
            period_s=period_s,
            authenticates=None if spec.authenticates is None else names.get(
                spec.authenticates, spec.authenticates.__name__),
        ))
    return BusBudget(control_rate_hz, tuple(frames))


def authentication_options(specs: Iterable[MessageSpec]) -> list[tuple[type, ...]]:
    """Every non-empty combination of authenticated streams the DBC offers, smallest first."""
    streams = [spec.authenticates for spec in specs if spec.authenticates is not None]
    return [combination for size in range(1, len(streams) + 1)
            for combination in itertools.combinations(streams, size)]


def format_report(specs: Iterable[MessageSpec], control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ,
                  source: str = "dbc/pneusus.dbc") -> str:
    """The text of ``pneusus-hil dbc-report``."""
    specs = tuple(specs)
    result = budget(specs, control_rate_hz)
    options = authentication_options(specs)
    everything = budget(specs, control_rate_hz, [spec.frame_type for spec in specs])
    low, high = REPORT_BITRATES_BIT_S
    lines = [
        f"CAN bus budget of {source}: classic CAN, worst-case bit stuffing, "
        f"control rate {control_rate_hz:g} Hz (period {1000.0 / control_rate_hz:.3f} ms)",
        "",
        f"{'frame':<22}{'id':>7}{'bytes':>6}{'E2E':>5}{'bits':>6}{'worst':>7}{'period ms':>11}"
        f"{'rate Hz':>9}{'bit/s':>9}{'% 500k':>8}{'% 1M':>7}",
    ]
    for frame in everything.frames:
        period = "event" if frame.period_s is None else f"{frame.period_s * 1000:.3f}"
        protection = "MAC" if frame.authenticates else "P2" if frame.e2e_protected else "-"
        lines.append(
            f"{frame.name:<22}{frame.arbitration_id:>#7x}{frame.length_bytes:>6}"
            f"{protection:>5}{frame.nominal_bits:>6}"
            f"{frame.worst_case_bits:>7}{period:>11}{frame.rate_hz:>9.1f}"
            f"{frame.bits_per_s:>9.0f}{100 * frame.share(low):>8.2f}{100 * frame.share(high):>7.2f}"
        )
    lines.append(
        f"{'total':<22}{'':>7}{'':>6}{'':>5}{'':>6}{'':>7}{'':>11}{'':>9}"
        f"{result.total_bits_per_s:>9.0f}{100 * result.load(low):>8.2f}"
        f"{100 * result.load(high):>7.2f}"
    )
    if options:
        lines.append("(total: without the MAC frames, the default; with them below)")
    lines.append("")
    for bitrate in REPORT_BITRATES_BIT_S:
        load = result.load(bitrate)
        verdict = "within" if load <= LOAD_LIMIT else "OVER"
        lines.append(
            f"load at {_bitrate_text(bitrate)}: {100 * load:.2f} % "
            f"({verdict} the {100 * LOAD_LIMIT:.0f} % budget)"
        )
    lines.append("")
    for bitrate in REPORT_BITRATES_BIT_S:
        lines.append(
            f"highest control rate under {100 * LOAD_LIMIT:.0f} % load at "
            f"{_bitrate_text(bitrate)}: {result.max_control_rate_hz(bitrate)} Hz"
        )
    if options:
        lines.append("")
        lines.append("with authenticated streams ([security] authenticate_sensor_frames / "
                     "authenticate_valve_commands):")
        for option in options:
            secured = budget(specs, control_rate_hz, option)
            added = [frame.name for frame in secured.frames if frame.authenticates]
            lines.append(f"  + {' + '.join(added)}: {secured.total_bits_per_s:.0f} bit/s, "
                         f"{_shares(secured)}")
            highest = ", ".join(
                f"{secured.max_control_rate_hz(bitrate)} Hz at {_bitrate_text(bitrate)}"
                for bitrate in REPORT_BITRATES_BIT_S
            )
            lines.append(f"    highest control rate under {100 * LOAD_LIMIT:.0f} % load: {highest}")
    lines.append("")
    lines.append("configured control rates:")
    for rate in CONFIGURED_CONTROL_RATES_HZ:
        other = budget(specs, rate)
        shares = ", ".join(
            f"{100 * other.load(bitrate):.2f} % at {_bitrate_text(bitrate)}"
            + ("" if other.load(bitrate) <= LOAD_LIMIT else " (over budget)")
            for bitrate in REPORT_BITRATES_BIT_S
        )
        lines.append(f"  {rate:>6g} Hz: {shares}")
    if options:
        lines.append("configured control rates, every stream authenticated:")
        for rate in CONFIGURED_CONTROL_RATES_HZ:
            secured = budget(specs, rate, options[-1])
            lines.append(f"  {rate:>6g} Hz: {_shares(secured)}")
    return "\n".join(lines)


def _shares(result: BusBudget) -> str:
    return ", ".join(
        f"{100 * result.load(bitrate):.2f} % at {_bitrate_text(bitrate)}"
        + ("" if result.load(bitrate) <= LOAD_LIMIT else " (over budget)")
        for bitrate in REPORT_BITRATES_BIT_S
    )


def _bitrate_text(bitrate_bit_s: int) -> str:
    if bitrate_bit_s % 1_000_000 == 0:
        return f"{bitrate_bit_s // 1_000_000} Mbit/s"
    return f"{bitrate_bit_s // 1000} kbit/s"
