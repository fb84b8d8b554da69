"""The codec's per-period fast paths: each message's packing and unpacking precomputed at start.

:class:`_Plan` holds, per DBC message, what :meth:`~pneusus_hil.can.codec.Codec.encode` and
:meth:`~pneusus_hil.can.codec.Codec.decode_intact` would otherwise look up by name every
period: the signals' DBC ranges (raw and scaled), their conversions (the integer linear ones
written out inline), the values cantools' strict mode accepts and where each signal's bits
sit, so that the payload is one little-endian integer. Anything a plan does not handle exactly
makes it return ``None`` and the codec takes its full (reference) path, which raises the
error with its message; the results are tested equal in ``tests/can/test_codec_fast_path.py``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from cantools.database.can import Message as DbcMessage
from cantools.database.can.signal import Signal
from cantools.database.conversion import LinearConversion

from pneusus_hil.can import e2e
from pneusus_hil.can.bindings import _Binding
from pneusus_hil.can.frames import FaultFlag, Frame

_NUMERIC_KINDS = ("number", "integer")


def _strict_accepts(signal: Signal, value: int | float) -> bool:
    """cantools' strict encoder accepts the scaled ``value`` for ``signal`` (its range check
    with its tolerance, or a raw value of its value table)."""
    conversion = signal.conversion
    if conversion.choices and conversion.numeric_scaled_to_raw(value) in conversion.choices:
        return True
    tolerance = abs(conversion.scale) * 1e-6
    return not ((signal.minimum is not None and value < signal.minimum - tolerance)
                or (signal.maximum is not None and value > signal.maximum + tolerance))


@dataclass(frozen=True)
class _Bits:
    """Where one signal's raw value sits in the payload read as a little-endian integer.

    Only for an Intel (little-endian) signal with an integer raw value, the layout of every
    signal of the pneusus DBC; cantools' bitstruct codec puts raw bit ``i`` of such a signal
    at payload bit ``start + i`` (byte ``(start + i) // 8``, LSB first)."""

    start: int
    mask: int
    """``2**length - 1``."""
    sign_bit: int
    """``2**(length - 1)`` for a two's-complement signal, 0 for an unsigned one."""
    raw_low: int
    raw_high: int
    """The raw values the signal's bits can hold."""

    def fits(self, raw: object) -> bool:
        """``raw`` is an ``int`` the signal's bits can hold."""
        return type(raw) is int and self.raw_low <= raw <= self.raw_high


def _bits_of(signal: Signal) -> _Bits | None:
    """The :class:`_Bits` of ``signal``, or ``None`` when the fast paths do not handle it."""
    if signal.byte_order != "little_endian" or signal.conversion.is_float:
        return None
    length = signal.length
    if signal.is_signed:
        return _Bits(signal.start, (1 << length) - 1, 1 << (length - 1),
                     -(1 << (length - 1)), (1 << (length - 1)) - 1)
    return _Bits(signal.start, (1 << length) - 1, 0, 0, (1 << length) - 1)


@dataclass(frozen=True)
class _FieldPlan:
    """One field's precomputed checks and bits (see :class:`_Plan`)."""

    field: str
    signal: str
    kind: str
    low: float
    high: float
    integral: bool
    """The signal has scale 1 and offset 0: a float must be a whole number (full path)."""
    to_scaled: Any
    """The signal's cantools ``raw_to_scaled`` (bound once)."""
    to_raw: Any
    """The signal's cantools ``numeric_scaled_to_raw`` (bound once)."""
    linear: bool
    """The conversion is cantools' integer :class:`LinearConversion`, whose two methods are
    ``raw * scale + offset`` and ``round((value - offset) / scale)``: written out in the
    per-period loops (a call less per signal), the same operations on the same numbers."""
    scale: float
    offset: float
    enum_type: type[enum.IntEnum] | None
    flag_bits: int
    encodable: dict[int, int]
    """Enum, bool and flag fields: the values cantools' strict mode accepts (and the bits
    hold), each with its raw value on the wire."""
    index: int
    """The signal's position in the message's signals (the raw values of a decode)."""
    start: int
    mask: int
    raw_low: int
    raw_high: int
    """The field's signal :class:`_Bits`, flattened for the per-period loop."""


class _Plan:
    """The per-period work of one message done once at start: its signals' DBC ranges (raw and
    scaled), their conversions, the values cantools' strict mode accepts and where each
    signal's bits sit, so that encoding and decoding an ordinary frame takes no look-up by
    name, no second range check and no trip through cantools' generic codec (a dictionary of
    values per frame and two bitstruct passes): the payload is one integer, each signal's raw
    value (converted by the signal's own cantools conversion) shifted to its start bit.

    Every fast method returns ``None`` for anything it does not handle exactly (a value out
    of range, not a plain number, an undefined enum value...); the codec then takes its full
    path, which raises the error with its message. A message with a signal the bit layout
    does not cover (Motorola byte order, a float raw value: none in the pneusus DBC) has no
    fast path. The fast results are the full path's (tested equal in
    ``tests/can/test_codec_fast_path.py``)."""

    def __init__(self, binding: _Binding, message: DbcMessage, spec_e2e: e2e.Profile2 | None
                 ) -> None:
        self.message = message
        self.frame_type = binding.frame_type
        self.e2e = spec_e2e
        self.length_bytes = message.length
        self.counter_signal = binding.counter_signal
        self.crc_signal = binding.crc_signal
        signals = list(message.signals)
        bits = [_bits_of(signal) for signal in signals]
        position = {signal.name: index for index, signal in enumerate(signals)}
        self.fast = (all(item is not None for item in bits) and not message.is_multiplexed()
                     and not message.is_container)
        """The bit layout covers every signal: the fast paths run (else the full path)."""
        no_bits = _Bits(0, 0, 0, 0, -1)
        fields: list[_FieldPlan] = []
        for item in binding.fields:
            index = position[item.signal]
            signal = signals[index]
            field_bits = bits[index] or no_bits
            assert signal.minimum is not None and signal.maximum is not None
            to_raw = signal.conversion.numeric_scaled_to_raw
            accepted = {  # fits() holds for ints only
                value: int(to_raw(value)) for value in range(256)
                if _strict_accepts(signal, value) and field_bits.fits(to_raw(value))
            } if item.kind in ("enum", "bool", "flag") else {}
            fields.append(_FieldPlan(
                field=item.field, signal=item.signal, kind=item.kind,
                low=float(signal.minimum), high=float(signal.maximum),
                integral=signal.scale == 1 and signal.offset == 0,
                to_scaled=signal.conversion.raw_to_scaled, to_raw=to_raw,
                linear=type(signal.conversion) is LinearConversion
                and not signal.conversion.is_float,
                scale=signal.conversion.scale, offset=signal.conversion.offset,
                enum_type=item.enum_type, flag_bits=int(item.flag), encodable=accepted,
                index=index, start=field_bits.start, mask=field_bits.mask,
                raw_low=field_bits.raw_low, raw_high=field_bits.raw_high,
            ))
        self.fields = tuple(fields)
        self.wire_signals = tuple(
            (item.start, item.mask, item.sign_bit, *_raw_range(signal))
            for item, signal in zip(bits, signals, strict=True) if item is not None
        )
        """Per signal (message order): start bit, mask, sign bit and the raw range that
        decodes into the DBC range (as :func:`pneusus_hil.can.codec._check_raw`)."""
        self.counter_range = (0, -1)
        self.counter_wire: dict[int, int] = {}
        """The E2E counter values and their raw values on the wire (the counter's bits)."""
        self.counter_start = 0
        self.counter_index = 0
        if binding.counter_signal is not None:
            self.counter_index = position[binding.counter_signal]
            counter = message.get_signal_by_name(binding.counter_signal)
            assert counter.minimum is not None and counter.maximum is not None
            self.counter_range = (int(counter.minimum), int(counter.maximum))
            counter_bits = bits[position[binding.counter_signal]] or no_bits
            self.counter_start = counter_bits.start
            self.counter_wire = {
                value: int(raw)  # fits() holds for ints only
                for value in range(self.counter_range[0], self.counter_range[1] + 1)
                if counter_bits.fits(raw := counter.conversion.numeric_scaled_to_raw(value))
            }
        self.crc_word = 0
        """The CRC signal's value 0 placed in the payload (E2E protection overwrites it)."""
        if binding.crc_signal is not None:
            crc = message.get_signal_by_name(binding.crc_signal)
            crc_bits = bits[position[binding.crc_signal]] or no_bits
            raw = crc.conversion.numeric_scaled_to_raw(0)
            if not (_strict_accepts(crc, 0) and crc_bits.fits(raw)):
                self.fast = False
            else:
                self.crc_word = (int(raw) & crc_bits.mask) << crc_bits.start

    def fast_payload(self, frame: object, counter: object) -> bytes | None:
        """The payload of ``frame`` before E2E protection (every value checked), or ``None``."""
        if not self.fast:
            return None
        word = self.crc_word
        for item in self.fields:
            value = getattr(frame, item.field)
            kind = item.kind
            if kind in _NUMERIC_KINDS:
                kind_of_value = type(value)
                if kind_of_value is float:
                    if item.integral or not item.low <= value <= item.high:
                        return None
                elif kind_of_value is int:
                    if not item.low <= value <= item.high:
                        return None
                else:
                    return None
                raw = (round((value - item.offset) / item.scale) if item.linear
                       else item.to_raw(value))
                if type(raw) is not int or not item.raw_low <= raw <= item.raw_high:
                    return None
                word |= (raw & item.mask) << item.start
                continue
            if kind == "enum":
                if type(value) is not item.enum_type:
                    return None
                raw = int(value)
            elif kind == "bool":
                if value is True:
                    raw = 1
                elif value is False:
                    raw = 0
                else:
                    return None
            else:  # flag
                if type(value) is not FaultFlag:
                    return None
                raw = 1 if int(value) & item.flag_bits else 0
            wire = item.encodable.get(raw)
            if wire is None:
                return None
            word |= (wire & item.mask) << item.start
        if self.counter_signal is not None:
            wire = self.counter_wire.get(counter) if type(counter) is int else None
            if wire is None:
                return None
            word |= wire << self.counter_start
        return word.to_bytes(self.length_bytes, "little")

    def fast_frame(self, payload: bytes | bytearray) -> Frame | None:
        """The frame of an intact ``payload`` (length and CRC checked), or ``None``."""
        if not self.fast or len(payload) != self.length_bytes:
            return None
        word = int.from_bytes(payload, "little")
        raws: list[int] = []
        for start, mask, sign_bit, low, high in self.wire_signals:
            raw = (word >> start) & mask
            if raw & sign_bit:
                raw -= sign_bit << 1
            if not low <= raw <= high:
                return None
            raws.append(raw)
        arguments: dict[str, Any] = {}
        for item in self.fields:
            raw = raws[item.index]
            value = raw * item.scale + item.offset if item.linear else item.to_scaled(raw, False)
            kind = item.kind
            if kind == "number":
                arguments[item.field] = float(value)
            elif kind == "integer":
                arguments[item.field] = int(value)
            elif kind == "enum":
                assert item.enum_type is not None
                try:
                    arguments[item.field] = item.enum_type(int(value))
                except ValueError:
                    return None
            elif kind == "bool":
                arguments[item.field] = bool(value)
            else:  # flag
                current = arguments.get(item.field, FaultFlag.NONE)
                arguments[item.field] = current | FaultFlag(item.flag_bits) if value else current
        if self.counter_signal is not None:
            arguments["counter"] = int(raws[self.counter_index])
        return self.frame_type(**arguments)


def _raw_range(signal: Signal) -> tuple[float, float]:
    """The raw values ``[low, high]`` that decode into the DBC range (as
    :func:`pneusus_hil.can.codec._check_raw`, which uses it too)."""
    assert signal.minimum is not None and signal.maximum is not None  # every signal has both
    low = signal.conversion.numeric_scaled_to_raw(signal.minimum)
    high = signal.conversion.numeric_scaled_to_raw(signal.maximum)
    return (high, low) if low > high else (low, high)
