"""From an estimate to what the controller is told: the one place both the daemon and the
offline sensor path build the controller's :class:`~pneusus_hil.control.base.Measurement`."""

from __future__ import annotations

from pneusus_hil.control.base import Measurement
from pneusus_hil.estimation.model_based import ModelBasedEstimator
from pneusus_hil.estimation.velocity import VelocityEstimate, VelocityEstimator


def controller_mass_kg(estimator: ModelBasedEstimator | VelocityEstimator) -> float | None:
    """The sprung mass in kg the controllers are told: the model-based estimator's identified
    mass as its model carries it (:attr:`ModelBasedEstimator.carried_mass_kg`), None (the
    controllers' nominal mass) without the mass identification or with the kinematic filter."""
    if isinstance(estimator, ModelBasedEstimator):
        return estimator.carried_mass_kg
    return None


def measurement_from_estimate(
    estimate: VelocityEstimate, bellow_pressure_pa: float, sprung_mass_kg: float | None = None
) -> Measurement:
    """The controller's measurement: filtered heights and estimated velocities, the sprung
    mass as identified (``sprung_mass_kg``, kg; None: unknown, the controllers' nominal one).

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
        sprung_mass_kg=sprung_mass_kg,
    )
