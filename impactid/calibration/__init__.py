"""Identification of a robot's own parameters from collision-free motion: the model the estimators use.

:mod:`impactid.calibration.fit`: physically consistent rigid-body parameters (log-Cholesky links), reflected
rotor inertia and joint friction, the posterior mode under a stated prior centred on the nominal model, on
windowed momentum increments (no measured acceleration needed), weighted per joint; the free-motion floor a
model leaves.  :mod:`impactid.calibration.friction`: the friction forms; :mod:`impactid.calibration.inertia`:
the pseudo-inertia and its log-Cholesky coordinates.
"""

from impactid.calibration.fit import (CalibrationError, CalibrationResult, NominalUncertainty, base_parameters,
                                      calibrate, free_motion_floor)

__all__ = ["CalibrationError", "CalibrationResult", "NominalUncertainty", "base_parameters", "calibrate",
           "free_motion_floor"]
