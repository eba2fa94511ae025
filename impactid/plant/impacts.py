"""Impact force profiles and contact geometry.

An impact is a world-frame force of fixed direction and a time profile, applied at a point fixed to
one link.  On the planar arm the point is ``d`` along the link's axis and the direction the angle
``angle_deg`` in the plane Oxz; on an n-DoF robot the point is given in the link's frame (on its
collision surface) and the direction as a world unit vector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PROFILES = ("rectangular", "half-sine", "ramp")
"""Known impact time profiles."""


class ContactGeometry:
    """Where a contact is and how its force points: ``d`` and ``angle_deg`` on the planar arm, a link-frame
    ``point`` and a world ``direction`` on an n-DoF robot (the fields of the dataclasses that use it)."""

    d: float | None
    angle_deg: float | None
    point: tuple[float, float, float] | None
    direction: tuple[float, float, float] | None

    @property
    def planar(self) -> bool:
        """Whether the contact is given the planar way (d, angle)."""
        return self.d is not None

    @property
    def local_point(self) -> np.ndarray:
        """Contact point in the link's frame, shape (3,), m."""
        if self.planar:
            return np.array([float(self.d), 0.0, 0.0])  # type: ignore[arg-type]
        return np.asarray(self.point, dtype=float)

    @property
    def unit_direction(self) -> np.ndarray:
        """Unit vector of the force on the link, world frame, shape (3,)."""
        if self.planar:
            a = np.deg2rad(float(self.angle_deg))  # type: ignore[arg-type]
            return np.array([np.cos(a), 0.0, np.sin(a)])
        return np.asarray(self.direction, dtype=float)


@dataclass(frozen=True)
class Impact(ContactGeometry):
    """A contact force on one link.

    Parameters
    ----------
    link : int
        Link in contact, 1-based.
    magnitude : float
        Peak force magnitude in N.
    t_start : float
        Start of the contact in s.
    duration : float
        Duration of the contact in s.
    profile : str
        ``"rectangular"`` (constant), ``"half-sine"`` (sin(pi u)) or ``"ramp"`` (linear rise u, then release),
        with u the fraction of the duration elapsed.
    d : float or None
        Planar arm: distance of the contact point from the link's joint along its axis, m.
    angle_deg : float or None
        Planar arm: direction of the force in the world Oxz plane, atan2(Fz, Fx), degrees.
    point : tuple of 3 float or None
        n-DoF robot: contact point in the link's frame, m.
    direction : tuple of 3 float or None
        n-DoF robot: unit direction of the force in the world frame.
    """

    link: int
    magnitude: float
    t_start: float
    duration: float
    profile: str = "rectangular"
    d: float | None = None
    angle_deg: float | None = None
    point: tuple[float, float, float] | None = None
    direction: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.link, (int, np.integer)) and self.link >= 1):
            raise ValueError(f"impact link must be a positive integer, got {self.link!r}")
        if self.profile not in PROFILES:
            raise ValueError(f"unknown impact profile {self.profile!r}; known: {', '.join(PROFILES)}")
        if not (self.duration > 0 and self.magnitude >= 0 and np.isfinite(self.magnitude) and np.isfinite(self.t_start)):
            raise ValueError("impact duration must be positive, magnitude non-negative, all finite")
        planar = self.d is not None and self.angle_deg is not None
        spatial = self.point is not None and self.direction is not None
        if planar == spatial:
            raise ValueError("an impact needs either d and angle_deg (planar) or point and direction (3-D)")
        if planar and self.d < 0:  # type: ignore[operator]
            raise ValueError("impact d must be non-negative")
        if spatial:
            u = np.asarray(self.direction, dtype=float)
            if u.shape != (3,) or abs(np.linalg.norm(u) - 1.0) > 1e-9:
                raise ValueError("impact direction must be a unit 3-vector")

    def scale(self, t: np.ndarray | float) -> np.ndarray:
        """Profile value in [0, 1] at times ``t`` (s); shape like ``t``."""
        t = np.asarray(t, dtype=float)
        u = (t - self.t_start) / self.duration
        inside = (u >= 0) & (u < 1)
        if self.profile == "rectangular":
            value = np.ones_like(u)
        elif self.profile == "half-sine":
            value = np.sin(np.pi * np.clip(u, 0.0, 1.0))
        else:
            value = np.clip(u, 0.0, 1.0)
        return np.where(inside, value, 0.0)

    def force(self, t: np.ndarray | float) -> np.ndarray:
        """World-frame force at times ``t``; shape ``np.shape(t) + (3,)``, in N."""
        return self.magnitude * self.scale(t)[..., None] * self.unit_direction

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        out: dict[str, object] = {"link": int(self.link), "magnitude": self.magnitude, "t_start": self.t_start,
                                  "duration": self.duration, "profile": self.profile}
        if self.planar:
            out.update(d=self.d, angle_deg=self.angle_deg)
        else:
            out.update(point=list(self.point), direction=list(self.direction))  # type: ignore[arg-type]
        return out
