"""Pure estimators of what the sensors do not measure (velocities, road, disturbance).

:class:`ModelBasedEstimator` (heights and bellow pressure, the daemon's estimator) and the
kinematic :class:`VelocityEstimator` (heights only, which it uses to validate its inputs).
"""

from pneusus_hil.estimation.model_based import ModelBasedEstimator, estimator_for
from pneusus_hil.estimation.model_design import (
    FilterDesign,
    ModelBasedEstimatorSettings,
    design_filter,
)
from pneusus_hil.estimation.velocity import (
    VelocityEstimate,
    VelocityEstimator,
    VelocityEstimatorSettings,
    steady_state_gain,
)

__all__ = [
    "FilterDesign",
    "ModelBasedEstimator",
    "ModelBasedEstimatorSettings",
    "VelocityEstimate",
    "VelocityEstimator",
    "VelocityEstimatorSettings",
    "design_filter",
    "estimator_for",
    "steady_state_gain",
]
