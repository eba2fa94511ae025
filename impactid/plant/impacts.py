"""Impact force profiles and contact geometry.

An impact is a world-frame force F = |F| (cos a, 0, sin a) applied at a point at distance ``d`` along
link ``link`` from its upstream joint, with a time profile of the given duration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PROFILES = ("rectangular", "half-sine", "ramp")
"""Known impact time profiles."""


@dataclass(frozen=True)
class Impact:
    """A contact force on one link.

    Parameters
    ----------
    link : int
        Link in contact, 1-based.
    d : float
        Distance of the contact point from the link's upstream joint, in m.
    magnitude : float
        Peak force magnitude in N.
    angle_deg : float
        Direction of the force in the world Oxz plane, atan2(Fz, Fx), in degrees.
    t_start : float
        Start of the contact in s.
    duration : float
        Duration of the contact in s.
    profile : str
        ``"rectangular"`` (constant), ``"half-sine"`` (sin(pi u)) or ``"ramp"`` (linear rise u, then release),
        with u the fraction of the duration elapsed.
    """

    link: int
    d: float
    magnitude: float
    angle_deg: float
    t_start: float
    duration: float
    profile: str = "rectangular"

    def __post_init__(self) -> None:
        if self.link not in (1, 2, 3):
            raise ValueError(f"impact link must be 1, 2 or 3, got {self.link!r}")
        if self.profile not in PROFILES:
            raise ValueError(f"unknown impact profile {self.profile!r}; known: {', '.join(PROFILES)}")
        if self.duration <= 0 or self.magnitude < 0 or self.d < 0:
            raise ValueError("impact duration must be positive, magnitude and d non-negative")

    @property
    def direction(self) -> np.ndarray:
        """Unit vector of the force in the world frame, shape (3,)."""
        a = np.deg2rad(self.angle_deg)
        return np.array([np.cos(a), 0.0, np.sin(a)])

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
        return self.magnitude * self.scale(t)[..., None] * self.direction

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {
            "link": self.link, "d": self.d, "magnitude": self.magnitude, "angle_deg": self.angle_deg,
            "t_start": self.t_start, "duration": self.duration, "profile": self.profile,
        }
