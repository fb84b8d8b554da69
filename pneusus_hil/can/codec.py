"""The codec of the pneusus CAN matrix: with :mod:`pneusus_hil.can.bindings` (which field is
which DBC signal) the only code that knows DBC message and signal names.

It loads ``dbc/pneusus.dbc`` with cantools in strict mode, encodes typed frames strictly
(every value range-checked; an error names the field, the DBC signal, the bound and the value),
applies E2E Profile 2 on send and checks it on receive (:mod:`pneusus_hil.can.e2e`, shared by
both sides), and decodes into the frozen dataclasses of :mod:`pneusus_hil.can.frames` in SI
units. :meth:`Codec.quantize` and :meth:`Codec.resolution` give the wire quantization so that
offline runs can apply exactly the same rounding. Ordinary frames take the per-message fast
paths precomputed at start (:mod:`pneusus_hil.can.fast_path`); anything else takes the full
path here, whose errors name the field, the signal, the bound and the value.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage
from cantools.database.can.signal import Signal

from pneusus_hil.can import e2e
from pneusus_hil.can.bindings import _BINDINGS, MessageSpec, _Binding, _Field, _spec_of
from pneusus_hil.can.fast_path import _Plan, _raw_range
from pneusus_hil.can.frames import FaultFlag, Frame
from pneusus_hil.can.wire_layout import expected_layout, fingerprint, first_difference, layout_of
from pneusus_hil.data import dbc_path as shipped_dbc_path
from pneusus_hil.errors import ConfigError, PneususError

DEFAULT_DBC_PATH = shipped_dbc_path()
"""The project's CAN matrix as shipped in the package (``dbc/pneusus.dbc`` of the repository)."""


class CodecError(PneususError, ValueError):
    """A frame cannot be encoded or decoded. ``kind`` names the receive-monitor failure kind."""

    kind = "codec"


class UnknownFrameError(CodecError):
    """The arbitration identifier is not in the DBC."""

    kind = "unknown_id"


class FrameLengthError(CodecError):
    """The data length differs from the DBC message length."""

    kind = "length"


class E2eCrcError(CodecError):
    """The E2E Profile 2 CRC in byte 0 does not match."""

    kind = "crc"


class SignalRangeError(CodecError):
    """A value lies outside its DBC range, is not finite, or is not a defined enum value."""

    kind = "out_of_range"


class Codec:
    """Strict encoder/decoder between typed frames and 8-byte CAN payloads."""

    def __init__(self, database: Database, source: str = "<database>",
                 check_layout: bool = True) -> None:
        self._source = source
        self.layout = layout_of(database)
        self.fingerprint = fingerprint(self.layout)
        """The 32-bit fingerprint of this DBC's wire layout (sent in the layout frames)."""
        if check_layout:
            difference = first_difference(expected_layout(), self.layout)
            if difference is not None:
                raise ConfigError("dbc", source, "the wire layout differs from the one "
                                  f"pneusus-hil was built for: {difference}")
        self._bindings: dict[type, _Binding] = {b.frame_type: b for b in _BINDINGS}
        self._messages: dict[type, DbcMessage] = {}
        self._specs: dict[type, MessageSpec] = {}
        self._by_id: dict[tuple[int, bool], type] = {}
        dbc_names = {message.name for message in database.messages}
        missing = [b.message for b in _BINDINGS if b.message not in dbc_names]
        extra = sorted(dbc_names - {b.message for b in _BINDINGS})
        if missing or extra:
            raise ConfigError("dbc", source, f"messages missing {missing}, unexpected {extra}")
        for binding in _BINDINGS:
            message = database.get_message_by_name(binding.message)
            self._check_binding(binding, message)
            spec = _spec_of(message, binding, source)
            self._messages[binding.frame_type] = message
            self._specs[binding.frame_type] = spec
            self._by_id[(spec.arbitration_id, spec.is_extended_id)] = binding.frame_type
        self._plans: dict[type, _Plan] = {
            frame_type: _Plan(self._bindings[frame_type], message, self._specs[frame_type].e2e)
            for frame_type, message in self._messages.items()
        }

    @classmethod
    def from_dbc(cls, path: str | Path = DEFAULT_DBC_PATH, check_layout: bool = True) -> Codec:
        """Load a DBC file in cantools' strict mode; errors become :class:`ConfigError`.

        With ``check_layout`` (the default, and what the daemon and the emulator use) a DBC
        whose wire layout differs from :func:`~pneusus_hil.can.wire_layout.expected_layout`
        is refused, the message naming the first difference."""
        dbc_path = Path(path)
        try:
            database = cantools.database.load_file(dbc_path, database_format="dbc", strict=True)
        except FileNotFoundError:
            raise ConfigError("dbc", str(dbc_path), "no such file") from None
        except Exception as error:  # cantools raises several parser-specific types
            raise ConfigError("dbc", str(dbc_path), f"not a valid DBC ({error})") from None
        assert isinstance(database, Database)
        return cls(database, str(dbc_path), check_layout)

    @property
    def specs(self) -> tuple[MessageSpec, ...]:
        """Every message, in DBC order."""
        return tuple(self._specs.values())

    def spec(self, frame_type: type) -> MessageSpec:
        """The message specification of a frame type."""
        try:
            return self._specs[frame_type]
        except KeyError:
            raise CodecError(f"{frame_type!r} is not a frame type of the pneusus DBC") from None

    def spec_for_id(self, arbitration_id: int, is_extended_id: bool = False) -> MessageSpec | None:
        """The message with this identifier, or ``None`` when the DBC has none."""
        frame_type = self._by_id.get((arbitration_id, is_extended_id))
        return None if frame_type is None else self._specs[frame_type]

    def can_filters(self, frame_types: Iterable[type]) -> list[dict[str, int | bool]]:
        """python-can ``can_filters`` that pass exactly the identifiers of ``frame_types``.

        One exact-match filter per message (``can_mask`` 0x7FF for 11-bit identifiers,
        0x1FFFFFFF for 29-bit ones, ``extended`` set), in DBC order; see
        :meth:`can.BusABC.set_filters`. An empty selection raises (an empty python-can filter
        list would pass every frame).
        """
        wanted = set(frame_types)
        filters: list[dict[str, int | bool]] = []
        for spec in self.specs:
            if spec.frame_type in wanted:
                wanted.discard(spec.frame_type)
                mask = 0x1FFFFFFF if spec.is_extended_id else 0x7FF
                filters.append({"can_id": spec.arbitration_id, "can_mask": mask,
                                "extended": spec.is_extended_id})
        if wanted:
            names = ", ".join(sorted(frame_type.__name__ for frame_type in wanted))
            raise CodecError(f"not frame types of the pneusus DBC: {names}")
        if not filters:
            raise CodecError("a receive filter needs at least one frame type")
        return filters

    def encode(self, frame: Frame, counter: int | None = None) -> bytes:
        """Encode ``frame`` strictly (range-checked) and apply E2E Profile 2 where the DBC says.

        ``counter`` (an E2E-protected frame only) replaces ``frame.counter``, so a sender need
        not copy the frame to number it. Values that pass the precomputed checks of the
        message's :class:`_Plan` (every one a plain number within its DBC range, every signal
        present: what cantools' strict mode checks, and tighter) are packed by the plan (each
        signal's cantools conversion, its DBC bit position) without cantools' strict re-check;
        anything else takes the full path, which raises the error naming the field, the
        signal, the bound and the value.
        """
        frame_type = type(frame)
        plan = self._plans.get(frame_type)
        if plan is None:
            raise CodecError(f"{frame_type!r} is not a frame type of the pneusus DBC")
        if counter is None:
            counter = frame.counter if plan.counter_signal is not None else None
        data = plan.fast_payload(frame, counter)
        if data is None:
            return self._encode_checked(frame, counter)
        if plan.e2e is not None:
            data = plan.e2e.protect(data, counter)
        return data

    def _encode_checked(self, frame: Frame, counter: int | None) -> bytes:
        """:meth:`encode` with every check and its error message (the reference path)."""
        binding = self._binding(type(frame))
        message = self._messages[type(frame)]
        spec = self._specs[type(frame)]
        values: dict[str, Any] = {}
        for item in binding.fields:
            signal = message.get_signal_by_name(item.signal)
            values[item.signal] = self._signal_value(frame, item, signal, binding)
        if binding.counter_signal is not None:
            values[binding.counter_signal] = self._checked_number(
                frame, "counter", counter, message, binding.counter_signal, ""
            )
        if binding.crc_signal is not None:
            values[binding.crc_signal] = 0
        data = message.encode(values, scaling=True, strict=True)
        if spec.e2e is not None:
            data = spec.e2e.protect(data, int(values[binding.counter_signal]))
        return bytes(data)

    def to_message(self, frame: Frame, timestamp_s: float = 0.0,
                   counter: int | None = None) -> can.Message:
        """Encode ``frame`` into a classic CAN :class:`can.Message` (timestamp passed in;
        ``counter`` as in :meth:`encode`)."""
        spec = self.spec(type(frame))
        return can.Message(
            timestamp=timestamp_s,
            arbitration_id=spec.arbitration_id,
            is_extended_id=spec.is_extended_id,
            data=self.encode(frame, counter),
            is_fd=False,
            is_rx=False,
        )

    def decode(self, arbitration_id: int, data: bytes | bytearray, *,
               is_extended_id: bool = False, allow_undefined_choices: bool = False) -> Frame:
        """Check length, E2E CRC and every range, then decode into a frame in SI units.

        Raises :class:`UnknownFrameError`, :class:`FrameLengthError`, :class:`E2eCrcError` or
        :class:`SignalRangeError` (their ``kind`` is the receive-monitor failure kind). With
        ``allow_undefined_choices`` an enumerated field whose raw value lies in its DBC range
        but names no defined choice decodes to that raw value (an ``int``) instead of raising:
        the daemon authenticates a supervisor request that names an unknown controller before
        it refuses it (a forged frame must not count as a request).
        """
        spec = self.spec_for_id(arbitration_id, is_extended_id)
        if spec is None:
            raise UnknownFrameError(f"identifier 0x{arbitration_id:X} is not in {self._source}")
        payload = bytes(data)
        if len(payload) != spec.length_bytes:
            raise FrameLengthError(
                f"{spec.name}: expected {spec.length_bytes} bytes, got {len(payload)}"
            )
        if spec.e2e is not None and not spec.e2e.crc_is_valid(payload):
            raise E2eCrcError(f"{spec.name}: E2E Profile 2 CRC mismatch in {payload.hex(' ')}")
        return self.decode_intact(spec, payload, allow_undefined_choices)

    def decode_intact(self, spec: MessageSpec, payload: bytes, allow_undefined_choices: bool
                      = False) -> Frame:
        """:meth:`decode` of a payload whose length and E2E CRC the caller has checked already
        (the receive monitor checks them before the counter): the ranges and the fields.

        The precomputed :class:`_Plan` checks every raw value against its DBC range and scales
        it as cantools does (``raw * scale + offset``); a payload it does not pass takes the
        full path, which raises the error naming the signal, the value and the range.
        """
        frame = self._plans[spec.frame_type].fast_frame(payload)
        if frame is not None:
            return frame
        return self._decode_fields(spec, payload, allow_undefined_choices)

    def _decode_fields(self, spec: MessageSpec, payload: bytes,
                       allow_undefined_choices: bool) -> Frame:
        """Ranges and fields with every check and its error message (the reference path)."""
        binding = self._bindings[spec.frame_type]
        message = self._messages[spec.frame_type]
        raw = message.decode(payload, decode_choices=False, scaling=False)
        for name, raw_value in raw.items():
            _check_raw(message.get_signal_by_name(name), raw_value, spec.name)
        arguments: dict[str, Any] = {}
        for item in binding.fields:
            signal = message.get_signal_by_name(item.signal)
            value = signal.conversion.raw_to_scaled(raw[item.signal], decode_choices=False)
            arguments[item.field] = _from_signal(item, value, arguments.get(item.field), spec.name,
                                                 allow_undefined_choices)
        if binding.counter_signal is not None:
            arguments["counter"] = int(raw[binding.counter_signal])
        return spec.frame_type(**arguments)

    def decode_message(self, message: can.Message) -> Frame:
        """:meth:`decode` for a :class:`can.Message`."""
        return self.decode(message.arbitration_id, message.data,
                           is_extended_id=message.is_extended_id)

    def resolution(self, frame_type: type, field: str) -> float:
        """Quantization step of a numeric field in its SI unit (e.g. 1e-5 m for heights)."""
        return float(self._numeric_signal(frame_type, field).scale)

    def limits(self, frame_type: type, field: str) -> tuple[float, float]:
        """The DBC range ``(minimum, maximum)`` of a numeric field in its SI unit."""
        signal = self._numeric_signal(frame_type, field)
        assert signal.minimum is not None and signal.maximum is not None
        return float(signal.minimum), float(signal.maximum)

    def quantize(self, frame_type: type, field: str, value: float) -> float:
        """The value a receiver decodes when ``value`` is sent: the exact wire rounding."""
        signal = self._numeric_signal(frame_type, field)
        binding = self._binding(frame_type)
        message = self._messages[frame_type]
        item = next(f for f in binding.fields if f.field == field)
        checked = self._checked_number(
            frame_type, field, value, message, item.signal, item.unit
        )
        raw = signal.conversion.numeric_scaled_to_raw(checked)
        return float(signal.conversion.raw_to_scaled(raw, decode_choices=False))

    def quantize_array(self, frame_type: type, field: str, values: Iterable[float]) -> np.ndarray:
        """:meth:`quantize` applied element-wise (for offline runs of recorded signals)."""
        return np.array([self.quantize(frame_type, field, float(v)) for v in values], dtype=float)

    def _binding(self, frame_type: type) -> _Binding:
        try:
            return self._bindings[frame_type]
        except KeyError:
            raise CodecError(f"{frame_type!r} is not a frame type of the pneusus DBC") from None

    def _numeric_signal(self, frame_type: type, field: str) -> Signal:
        binding = self._binding(frame_type)
        for item in binding.fields:
            if item.field == field and item.kind == "number":
                return self._messages[frame_type].get_signal_by_name(item.signal)
        numeric = [f.field for f in binding.fields if f.kind == "number"]
        raise CodecError(
            f"{frame_type.__name__} has no numeric field {field!r}; numeric: {numeric}"
        )

    def _signal_value(self, frame: Frame, item: _Field, signal: Signal, binding: _Binding) -> Any:
        value = getattr(frame, item.field)
        message = self._messages[type(frame)]
        if item.kind == "flag":
            return 1 if FaultFlag(value) & item.flag else 0
        if item.kind == "bool":
            if not isinstance(value, bool):
                raise SignalRangeError(
                    f"{type(frame).__name__}.{item.field} = {value!r}: must be True or False "
                    f"(DBC signal {binding.message}.{item.signal})"
                )
            return int(value)
        if item.kind == "enum":
            assert item.enum_type is not None
            try:
                member = item.enum_type(value)
            except ValueError:
                allowed = ", ".join(m.name for m in item.enum_type)
                raise SignalRangeError(
                    f"{type(frame).__name__}.{item.field} = {value!r}: not one of {allowed} "
                    f"(DBC signal {binding.message}.{item.signal})"
                ) from None
            return int(member)
        return self._checked_number(frame, item.field, value, message, item.signal, item.unit)

    @staticmethod
    def _checked_number(owner: object, field: str, value: object, message: DbcMessage,
                        signal_name: str, unit: str) -> float | int:
        owner_name = owner.__name__ if isinstance(owner, type) else type(owner).__name__
        where = f"(DBC signal {message.name}.{signal_name})"
        signal = message.get_signal_by_name(signal_name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SignalRangeError(f"{owner_name}.{field} = {value!r}: must be a number {where}")
        if not math.isfinite(value):
            raise SignalRangeError(f"{owner_name}.{field} = {value!r}: must be finite {where}")
        unit_text = f" {unit}" if unit else ""
        if signal.minimum is not None and value < signal.minimum:
            raise SignalRangeError(
                f"{owner_name}.{field} = {_text(value)}{unit_text} is below the minimum "
                f"{_text(signal.minimum)}{unit_text} {where}"
            )
        if signal.maximum is not None and value > signal.maximum:
            raise SignalRangeError(
                f"{owner_name}.{field} = {_text(value)}{unit_text} is above the maximum "
                f"{_text(signal.maximum)}{unit_text} {where}"
            )
        if signal.scale == 1 and signal.offset == 0 and isinstance(value, float):
            if not value.is_integer():
                raise SignalRangeError(
                    f"{owner_name}.{field} = {value!r}: must be an integer {where}"
                )
            return int(value)
        return value

    def _check_binding(self, binding: _Binding, message: DbcMessage) -> None:
        bound = {item.signal for item in binding.fields}
        bound |= {name for name in (binding.crc_signal, binding.counter_signal) if name}
        present = {signal.name for signal in message.signals}
        if bound != present:
            raise ConfigError(
                "dbc", self._source,
                f"message {message.name} must have exactly the signals {sorted(bound)}, "
                f"has {sorted(present)}",
            )



def _text(value: float) -> str:
    """A value for an error message: whole numbers in full (32-bit fields), others as %g."""
    if isinstance(value, int) or (math.isfinite(value) and float(value).is_integer()
                                  and abs(value) < 1e15):
        return str(int(value))
    return f"{value:g}"


def _check_raw(signal: Signal, raw_value: float, message_name: str) -> None:
    """Reject a received raw value whose physical value lies outside the DBC range."""
    low, high = _raw_range(signal)
    if not low <= raw_value <= high:
        value = signal.conversion.raw_to_scaled(raw_value, decode_choices=False)
        unit = f" {signal.unit}" if signal.unit else ""
        raise SignalRangeError(
            f"{message_name}.{signal.name} = {value:g}{unit} is outside the range "
            f"[{signal.minimum:g}, {signal.maximum:g}]{unit}"
        )


def _from_signal(item: _Field, value: float, current: object, message_name: str,
                 allow_undefined_choices: bool = False) -> object:
    if item.kind == "flag":
        flags = FaultFlag(current) if current is not None else FaultFlag.NONE
        return flags | item.flag if value else flags
    if item.kind == "bool":
        return bool(value)
    if item.kind == "enum":
        assert item.enum_type is not None
        try:
            return item.enum_type(int(value))
        except ValueError:
            if allow_undefined_choices:
                return int(value)
            raise SignalRangeError(
                f"{message_name}.{item.signal} = {value:g} is not a defined "
                f"{item.enum_type.__name__} value"
            ) from None
    if item.kind == "integer":
        return int(value)
    return float(value)


class FramePacker:
    """Sending side: fills in the E2E counter per message (opendbc's packer, minus its pitfalls).

    The first frame of each message carries counter 1 (AUTOSAR: the counter is incremented before
    it is written), then 2, ... 15, 0, 1, ... An unknown frame type raises instead of sending.
    The counter goes to the encoder, the frame is not copied (its own ``counter`` is ignored).
    """

    def __init__(self, codec: Codec) -> None:
        self._codec = codec
        self._last_counter: dict[type, int] = {}

    def pack(self, frame: Frame, timestamp_s: float = 0.0) -> can.Message:
        """Return ``frame`` as a :class:`can.Message` with the next counter of its message."""
        frame_type = type(frame)
        spec = self._codec.spec(frame_type)
        counter = None
        if spec.e2e is not None:
            counter = (self._last_counter.get(frame_type, 0) + 1) % e2e.COUNTER_MODULO
            self._last_counter[frame_type] = counter
        return can.Message(
            timestamp=timestamp_s,
            arbitration_id=spec.arbitration_id,
            is_extended_id=spec.is_extended_id,
            data=self._codec.encode(frame, counter),
            is_fd=False,
            is_rx=False,
        )

    def reset(self) -> None:
        """Start every message's counter again from 1."""
        self._last_counter.clear()
