"""The bump stops' force from the suspension deflection: the corner's data sheet, in one place.

A corner's stops are elastic bumpers that the suspension meets beyond its free travel; their
force, up on the body (down on the wheel), is::

    F_e(d) = (k e_c + k3 e_c^3) - (k e_r + k3 e_r^3),   e_c = max(-d - g_c, 0),
                                                         e_r = max(d - g_r, 0)

with d = z_s - z_u the deflection from ride height (m), g_c and g_r the free compression and
extension (m), k (N/m) and k3 (N/m^3) the rates of both stops. The plant emulator's physical
corner has the same law (:mod:`plant_emulator.physical`, written for its own model); the
daemon's estimation takes it from here: the static-pressure reference
(:mod:`pneusus_hil.estimation.static_pressure`) and the model-based filter
(:mod:`pneusus_hil.estimation.model_based`), which is told the force as a known input.
"""

from __future__ import annotations

BUMP_STOP_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "compression_stop_gap_m": (0.0, 1.0),
    "rebound_stop_gap_m": (0.0, 1.0),
    "bump_stop_stiffness_n_m": (0.0, 1e8),
    "bump_stop_cubic_stiffness_n_m3": (0.0, 1e14),
}
"""The corner's stop data as configuration fields (the same names, meaning and bounds in
``[static_pressure]`` and ``[estimator]``): the gaps in m, the rates in N/m and N/m^3."""
BUMP_STOP_FIELDS: tuple[str, ...] = tuple(BUMP_STOP_BOUNDS)


def bump_stop_force_n(
    deflection_m: float,
    compression_gap_m: float,
    rebound_gap_m: float,
    stiffness_n_m: float,
    cubic_stiffness_n_m3: float,
) -> float:
    """F_e(d) in N, up on the body, for the deflection ``deflection_m`` (m, positive in
    extension); 0 within the free travel."""
    k, k3 = stiffness_n_m, cubic_stiffness_n_m3
    compression_m = -deflection_m - compression_gap_m
    if compression_m > 0.0:
        return compression_m * (k + k3 * compression_m * compression_m)
    rebound_m = deflection_m - rebound_gap_m
    if rebound_m > 0.0:
        return -rebound_m * (k + k3 * rebound_m * rebound_m)
    return 0.0
