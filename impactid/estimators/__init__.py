"""External-torque estimators: the base class, the registry and the built-ins.

>>> from impactid.estimators import available, make
>>> available()[:4]
('direct', 'momentum', 'kalman', 'energy')
"""

from impactid.estimators.base import OUTPUTS, SIGNALS, Estimator
from impactid.estimators.registry import (
    BUILTINS, ENTRY_POINT_GROUP, EstimatorLoadError, available, get_class, make, refresh, registered,
)

__all__ = [
    "OUTPUTS", "SIGNALS", "Estimator", "BUILTINS", "ENTRY_POINT_GROUP", "EstimatorLoadError",
    "available", "get_class", "make", "refresh", "registered",
]
