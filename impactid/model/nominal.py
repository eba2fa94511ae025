"""The nominal model of a robot: its description (:mod:`impactid.robots`) turned into dynamics."""

from __future__ import annotations

import functools
from typing import Any

from impactid.model.base import RobotModel


def nominal_model(robot: Any, source: str = "nominal") -> RobotModel:
    """The nominal model of ``robot`` (a registry name, a URDF path or a
    :class:`~impactid.robots.registry.RobotSpec`): the paper's analytic arm for ``planar3``, Pinocchio
    on the robot's URDF otherwise.

    Raises
    ------
    RobotError
        The URDF cannot be read or its dynamics are not physical.
    """
    from impactid.robots import get_robot

    spec = get_robot(robot) if isinstance(robot, str) else robot
    return _nominal(spec, source)


@functools.lru_cache(maxsize=16)
def _nominal(spec: Any, source: str) -> RobotModel:
    from impactid.robots import RobotError
    from impactid.robots.planar_arm import RobotParams

    if spec.planar:
        from impactid.model.planar3 import Planar3Model

        return Planar3Model.from_params(RobotParams(), source=source)
    from impactid.model.urdf import URDFModel

    try:
        model = URDFModel(spec.urdf(), spec.name, source=source)
    except ValueError as exc:
        text = str(exc)
        raise RobotError(text if text.startswith(spec.name) else f"{spec.name}: {text}") from None
    except Exception as exc:  # noqa: BLE001 - Pinocchio's parser raises its own types
        raise RobotError(f"{spec.name}: Pinocchio cannot read the URDF ({type(exc).__name__}: {exc})") from None
    if spec.home and model.n_joints != len(spec.home):
        raise RobotError(f"{spec.name}: the URDF has {model.n_joints} movable joints, expected {len(spec.home)}")
    try:
        model.validate()
    except ValueError as exc:
        raise RobotError(f"{spec.name}: {exc}") from None
    return model
