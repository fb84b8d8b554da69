"""Property tests: any in-range frame survives encode -> decode within one quantization step."""

from __future__ import annotations

import dataclasses

from hypothesis import given, settings
from hypothesis import strategies as st

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import (
    AdaptationFrame,
    AuthenticationDiagnosticsFrame,
    ControllerSelection,
    DaemonState,
    FaultFlag,
    ReceiveDiagnosticsFrame,
    SensorFrame,
    StatusFrame,
    SupervisorRequest,
    ValveCommandFrame,
)

CODEC = Codec.from_dbc()  # hypothesis strategies are built at import time
EXAMPLES = settings(max_examples=150, deadline=None)


def physical(frame_type: type, field: str) -> st.SearchStrategy[float]:
    low, high = CODEC.limits(frame_type, field)
    return st.floats(min_value=low, max_value=high, allow_nan=False, allow_infinity=False)


counters = st.integers(min_value=0, max_value=15)
counts = st.integers(min_value=0, max_value=255)
controllers = st.sampled_from(list(ControllerSelection))
states = st.sampled_from(list(DaemonState))
faults = st.integers(min_value=0, max_value=255).map(FaultFlag)

FRAMES = st.one_of(
    st.builds(SensorFrame, physical(SensorFrame, "body_height_m"),
              physical(SensorFrame, "wheel_height_m"),
              physical(SensorFrame, "bellow_pressure_pa"), counters),
    st.builds(ValveCommandFrame, physical(ValveCommandFrame, "valve_voltage_v"), controllers,
              states, counters, counters),
    st.builds(SupervisorRequest, st.booleans(), controllers, counters, counts,
              st.integers(min_value=0, max_value=2**32 - 1)),
    st.builds(StatusFrame, states, faults, physical(StatusFrame, "tracking_error_m"),
              physical(StatusFrame, "ppf_bound_m"), counts, counters),
    st.builds(AdaptationFrame, physical(AdaptationFrame, "nussbaum_gain"),
              physical(AdaptationFrame, "theta"), controllers, counts, counters),
    st.builds(ReceiveDiagnosticsFrame, *([counts] * 8)),
    st.builds(AuthenticationDiagnosticsFrame, *([counts] * 6), counters),
)


@EXAMPLES
@given(FRAMES)
def test_round_trip_within_one_quantization_step(frame: object) -> None:
    spec = CODEC.spec(type(frame))
    decoded = CODEC.decode(spec.arbitration_id, CODEC.encode(frame))  # type: ignore[arg-type]
    for field in dataclasses.fields(frame):  # type: ignore[arg-type]
        sent, received = getattr(frame, field.name), getattr(decoded, field.name)
        if isinstance(sent, float):
            step = CODEC.resolution(type(frame), field.name)
            assert abs(received - sent) <= 0.5 * step * (1 + 1e-9), field.name
            assert received == CODEC.quantize(type(frame), field.name, sent), field.name
        else:
            assert received == sent, field.name


@EXAMPLES
@given(FRAMES)
def test_encode_decode_encode_is_stable(frame: object) -> None:
    spec = CODEC.spec(type(frame))
    wire = CODEC.encode(frame)  # type: ignore[arg-type]
    assert CODEC.encode(CODEC.decode(spec.arbitration_id, wire)) == wire
