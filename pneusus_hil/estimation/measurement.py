"""From an estimate to what the controller is told: the one place both the daemon and the
offline sensor path build the controller's :class:`~pneusus_hil.control.base.Measurement`."""

from __future__ import annotations

from pneusus_hil.control.base import Measurement
from pneusus_hil.estimation.velocity import VelocityEstimate


def measurement_from_estimate(estimate: VelocityEstimate, bellow_pressure_pa: float) -> Measurement:
    """The controller's measurement: filtered heights and estimated velocities, mass unknown.

    The estimator's filtered heights are used rather than the raw quantised ones: the
    command-filtered controllers differentiate their virtual controls twice, and a raw
    quantisation step in x1 becomes a spike in x3c' (the model-based estimator's body height
    is moreover conditioned so that its second difference is the velocity's first difference).
    Heights in m, velocities in m/s, the bellow pressure in Pa as measured.
    """
    return Measurement(
        body_height_m=estimate.body_height_m,
        body_velocity_m_s=estimate.body_velocity_m_s,
        wheel_height_m=estimate.wheel_height_m,
        wheel_velocity_m_s=estimate.wheel_velocity_m_s,
        bellow_pressure_pa=bellow_pressure_pa,
        sprung_mass_kg=None,
    )
