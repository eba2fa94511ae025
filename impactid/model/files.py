"""Models from their plain-data form (:meth:`RobotModel.to_dict`), checked: what a model file holds.

The planar arm's form carries its lengths and lumped parameters, a URDF robot's its URDF's hash and
Pinocchio's ten parameters per link.  What is not physical is refused by :func:`check_physical`, the one
feasibility check that the loader and calibration (:mod:`impactid.calibration`) both apply; reading the file
itself is :mod:`impactid.io.model_files`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from impactid.model.base import RobotModel

FEASIBILITY_POSES = 200
"""Seeded poses within the joint limits at which :func:`check_physical` checks the inertia matrix."""


def model_from_dict(data: dict[str, Any], robot: str | None = None) -> RobotModel:
    """A model from its :meth:`RobotModel.to_dict` form (``robot`` must match it when given), checked by
    :func:`check_physical` over the robot's joint limits."""
    if not isinstance(data, dict):
        raise ValueError("a model must be a JSON object")
    name = data.get("robot", "planar3")
    if not isinstance(name, str):
        raise ValueError("model 'robot' must be a name")
    if robot is not None and name != robot:
        raise ValueError(f"the model is for robot {name!r}, not {robot!r}")
    if name == "planar3":
        from impactid.model.planar3 import Planar3Model

        model: RobotModel = Planar3Model.from_dict(data)
    else:
        from impactid.model import nominal_model

        model = nominal_model(name).apply_dict(data)
    check_physical(model)
    return model


def joint_limits(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """The joint position limits the feasibility check samples, rad (each (n,)): a URDF's own limits (an
    unbounded or continuous joint: +-pi, one turn), the planar arm's +-pi."""
    n = model.n_joints
    limits = getattr(model, "position_limits", None)
    if limits is None:
        return np.full(n, -np.pi), np.full(n, np.pi)
    lower, upper = (np.asarray(x, dtype=float).copy() for x in limits)
    wide = ~np.isfinite(lower) | ~np.isfinite(upper) | (upper - lower > 4 * np.pi) | (upper <= lower)
    lower[wide], upper[wide] = -np.pi, np.pi
    return lower, upper


def check_physical(model: RobotModel, poses: int = FEASIBILITY_POSES, seed: int = 0) -> None:
    """Raise ValueError (naming the first violation) unless ``model`` is physically consistent.

    * URDF robot: every link's inertial parameters (:meth:`URDFModel.validate`: a positive mass, a
      positive-definite central inertia within the triangle inequality, i.e. a positive-definite pseudo-inertia),
      a non-negative reflected rotor inertia, Earth's gravity and a positive total mass;
    * planar arm: :meth:`Planar3Model.validate` (positive inertias and mass moments);
    * both: a positive-definite inertia matrix at ``poses`` seeded poses drawn uniformly within the joint
      limits (:func:`joint_limits`; with consistent links it is positive definite everywhere, the poses guard
      the planar arm's lumped parameters) and non-negative friction (:class:`JointFriction` enforces it).
    """
    model.validate()  # type: ignore[attr-defined]
    lower, upper = joint_limits(model)
    rng = np.random.default_rng(seed)
    q = lower + (upper - lower) * rng.random((poses, model.n_joints))
    eig = np.linalg.eigvalsh(model.mass_matrix(q))
    if not np.all(np.isfinite(eig)) or eig.min() <= 0:
        k = int(np.argmin(np.where(np.isfinite(eig), eig, -np.inf).min(axis=1)))
        raise ValueError("the parameters give an inertia matrix that is not positive definite at q = "
                         f"[{', '.join(f'{x:.3f}' for x in q[k])}] rad, within the joint limits")
    if model.total_mass is not None and not (np.isfinite(model.total_mass) and model.total_mass > 0):
        raise ValueError("the total mass must be positive")
    if not model.planar and not model.total_mass:
        raise ValueError("the total mass must be positive")
