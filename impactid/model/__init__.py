"""Dynamics models that estimators know (never the simulator)."""

from impactid.model.planar3 import THETA_NAMES, Planar3Model, lumped_parameters

__all__ = ["THETA_NAMES", "Planar3Model", "lumped_parameters"]
