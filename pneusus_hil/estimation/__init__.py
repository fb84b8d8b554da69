"""Pure estimators of what the sensors do not measure (body and wheel velocity)."""

from pneusus_hil.estimation.velocity import (
    VelocityEstimate,
    VelocityEstimator,
    VelocityEstimatorSettings,
    steady_state_gain,
)

__all__ = [
    "VelocityEstimate",
    "VelocityEstimator",
    "VelocityEstimatorSettings",
    "steady_state_gain",
]
