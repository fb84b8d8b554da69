"""The 2D quarter car drawn from the emulator's true states: road, wheel, bellow, body.

Pure geometry (numpy) in metres with y up; the logger flips y for Rerun's 2D view (y down).
Heights are drawn :data:`DISPLAY_GAIN` times larger than they are, so centimetre motions show
on a metre-sized drawing. The road is the recent history of the road height under the wheel,
scrolling to the left at :data:`ROAD_SCROLL_M_S`. Frames are drawn at a display rate
(:data:`DISPLAY_RATE_HZ` of plant time), not per control period.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

DISPLAY_RATE_HZ = 25.0
"""Frames per second of plant time (a film's rate: smooth enough for a drawing, and a sixth less of
the recording than 30)."""
DISPLAY_GAIN = 4.0
"""Drawn height per true height (dimensionless)."""
ROAD_SCROLL_M_S = 1.0
"""Drawn road length per second of plant time (m/s of the drawing)."""
ROAD_HISTORY_S = 1.5
WHEEL_RADIUS_M = 0.28
BODY_BOTTOM_AT_REST_M = 0.80
BODY_HALF_WIDTH_M = 0.45
BODY_HALF_HEIGHT_M = 0.14
BELLOW_HALF_WIDTH_M = 0.09
BELLOW_COILS = 5
PRESSURE_FOR_FULL_COLOUR_PA = 1.0e5
VIEW_X_RANGE_M = (-1.6, 0.8)
VIEW_Y_RANGE_M = (-1.35, 0.25)
"""Visual bounds of the 2D view in Rerun's coordinates (y down)."""


@dataclass(frozen=True)
class Drawing:
    """One frame, y up, metres of the drawing.

    Attributes:
        road: (n, 2) road polyline.
        wheel: (m, 2) closed circle polyline of the tyre.
        bellow: (k, 2) zigzag from the wheel centre to the body's bottom.
        wheel_center: (2,) centre of the tyre.
        body_center: (2,) centre of the body box.
        body_half_size: (2,) half width and half height of the body box.
        rest_line: (2, 2) the body bottom's rest height, for reference.
        bellow_color: RGB of the bellow, blue (vacuum) .. grey (static) .. red (pressure).
    """

    road: np.ndarray
    wheel: np.ndarray
    bellow: np.ndarray
    wheel_center: np.ndarray
    body_center: np.ndarray
    body_half_size: np.ndarray
    rest_line: np.ndarray
    bellow_color: tuple[int, int, int]


_CIRCLE = np.column_stack([
    np.cos(np.linspace(0.0, 2.0 * math.pi, 25)), np.sin(np.linspace(0.0, 2.0 * math.pi, 25))
])
ROAD_POINTS = 24
"""Points of the drawn road (1.5 m of drawing: one every 6 cm, smooth for the road's
wavelengths in the drawing, and a fifth of the recording's bytes of 120 points)."""


def pressure_color(pressure_pa: float) -> tuple[int, int, int]:
    """Grey at 0 Pa, towards red for positive and blue for negative bellow pressure."""
    share = max(-1.0, min(1.0, pressure_pa / PRESSURE_FOR_FULL_COLOUR_PA))
    if not math.isfinite(share):
        share = 0.0
    grey = np.array([150.0, 150.0, 150.0])
    target = np.array([214.0, 39.0, 40.0]) if share >= 0 else np.array([31.0, 119.0, 180.0])
    mixed = grey + abs(share) * (target - grey)
    return int(mixed[0]), int(mixed[1]), int(mixed[2])


def draw(body_height_m: float, wheel_height_m: float, road_heights: np.ndarray,
         road_ages_s: np.ndarray, bellow_pressure_pa: float) -> Drawing:
    """The frame for true heights (m) and the road's recent heights and their ages (s)."""
    gain = DISPLAY_GAIN
    road_x = -ROAD_SCROLL_M_S * road_ages_s
    road_y = gain * road_heights
    road = np.column_stack([np.append(road_x, VIEW_X_RANGE_M[1]), np.append(road_y, road_y[-1])])
    wheel_center = np.array([0.0, WHEEL_RADIUS_M + gain * wheel_height_m])
    wheel = wheel_center + WHEEL_RADIUS_M * _CIRCLE
    body_bottom_y = BODY_BOTTOM_AT_REST_M + gain * body_height_m
    coil_y = np.linspace(wheel_center[1], body_bottom_y, 2 * BELLOW_COILS + 1)
    coil_x = BELLOW_HALF_WIDTH_M * np.array(
        [0.0 if i in (0, 2 * BELLOW_COILS) else (1.0 if i % 2 else -1.0)
         for i in range(2 * BELLOW_COILS + 1)]
    )
    return Drawing(
        road=road,
        wheel=wheel,
        bellow=np.column_stack([coil_x, coil_y]),
        wheel_center=wheel_center,
        body_center=np.array([0.0, body_bottom_y + BODY_HALF_HEIGHT_M]),
        body_half_size=np.array([BODY_HALF_WIDTH_M, BODY_HALF_HEIGHT_M]),
        rest_line=np.array([[-BODY_HALF_WIDTH_M - 0.2, BODY_BOTTOM_AT_REST_M],
                            [BODY_HALF_WIDTH_M + 0.2, BODY_BOTTOM_AT_REST_M]]),
        bellow_color=pressure_color(bellow_pressure_pa),
    )


class RoadHistory:
    """The last :data:`ROAD_HISTORY_S` of road heights under the wheel (plant time, m)."""

    def __init__(self, rate_hz: float) -> None:
        self._samples: deque[tuple[float, float]] = deque(
            maxlen=max(2, int(ROAD_HISTORY_S * rate_hz) + 1)
        )

    def add(self, time_s: float, road_height_m: float) -> None:
        """Append one sample (plant time in s, road height in m)."""
        self._samples.append((time_s, road_height_m))

    def arrays(self, now_s: float,
               points: int = ROAD_POINTS) -> tuple[np.ndarray, np.ndarray]:
        """Road heights and their ages (s), oldest first, thinned to at most ``points``."""
        samples = np.array(self._samples) if self._samples else np.zeros((1, 2))
        step = max(1, len(samples) // points)
        chosen = samples[::-1][::step][::-1]
        return chosen[:, 1], now_s - chosen[:, 0]


def display_stride(rate_hz: float) -> int:
    """Every how many plant periods a frame is drawn (about :data:`DISPLAY_RATE_HZ`)."""
    return max(1, round(rate_hz / DISPLAY_RATE_HZ))
