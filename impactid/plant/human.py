"""A person's body region as the robot meets it: an effective mass behind a spring (ISO/TS 15066 Annex A).

ISO/TS 15066:2016 (Robots and robotic devices -- Collaborative robots), Annex A, models a body region in a
collision as an effective mass m_H behind a spring of constant K (Table A.3), and gives each region a
maximum permissible quasi-static contact force (Table A.2); a transient contact may reach twice that
(Annex A.3.2).  For a transient contact with a robot of effective mass m_R at relative speed v the spring
gives F_peak = v sqrt(K mu), mu = (1/m_H + 1/m_R)^-1, over a contact of pi sqrt(mu / K) seconds (A.3.3;
tested here); a quasi-static contact (clamping) holds the region against a fixed surface.

The plant simulates the contact (:class:`HumanContact`): the link's contact point advances into the
region along the force's line; the region's surface moves with its effective mass (transient) or stays
(clamping); the force is K times the penetration, zero once they part.  Duration and peak force emerge from
the arm's own speed and effective mass.

The values below are the standard's, per body region (the regions a cobot's links meet: the head and face,
whose contact the standard discourages altogether, are listed but not drawn).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impactid.plant.impacts import ContactGeometry

TRANSIENT_FACTOR = 2.0
"""A transient contact may reach this multiple of the quasi-static limit (ISO/TS 15066, A.3.2)."""


@dataclass(frozen=True)
class BodyRegion:
    """One body region of ISO/TS 15066 Annex A.

    Parameters
    ----------
    name : str
    effective_mass_kg : float
        m_H, Table A.3.
    spring_n_per_mm : float
        K, Table A.3.
    quasi_static_limit_n : float
        Maximum permissible quasi-static force, Table A.2.
    """

    name: str
    effective_mass_kg: float
    spring_n_per_mm: float
    quasi_static_limit_n: float

    @property
    def spring_n_per_m(self) -> float:
        """K in N/m."""
        return 1e3 * self.spring_n_per_mm

    @property
    def transient_limit_n(self) -> float:
        """Maximum permissible transient force, N (twice the quasi-static one)."""
        return TRANSIENT_FACTOR * self.quasi_static_limit_n

    def limit_n(self, kind: str) -> float:
        """The limit for a ``transient`` or a ``clamping`` (quasi-static) contact, N."""
        return self.transient_limit_n if kind == "transient" else self.quasi_static_limit_n

    def peak_force(self, speed: float, robot_mass: float) -> float:
        """The spring model's transient peak force, N, at relative ``speed`` (m/s) against a robot of
        effective mass ``robot_mass`` (kg)."""
        mu = 1.0 / (1.0 / self.effective_mass_kg + 1.0 / robot_mass)
        return float(speed * np.sqrt(self.spring_n_per_m * mu))

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {"name": self.name, "effective_mass_kg": self.effective_mass_kg, "spring_n_per_mm": self.spring_n_per_mm,
                "quasi_static_limit_n": self.quasi_static_limit_n, "transient_limit_n": self.transient_limit_n}


BODY_REGIONS: dict[str, BodyRegion] = {r.name: r for r in (
    BodyRegion("skull and forehead", 4.4, 150.0, 130.0),
    BodyRegion("face", 4.4, 75.0, 65.0),
    BodyRegion("neck", 1.2, 50.0, 150.0),
    BodyRegion("back and shoulders", 40.0, 35.0, 210.0),
    BodyRegion("chest", 40.0, 25.0, 140.0),
    BodyRegion("abdomen", 40.0, 10.0, 110.0),
    BodyRegion("pelvis", 40.0, 25.0, 180.0),
    BodyRegion("upper arms and elbows", 3.0, 30.0, 150.0),
    BodyRegion("lower arms and wrists", 2.0, 40.0, 160.0),
    BodyRegion("hands and fingers", 0.6, 75.0, 140.0),
    BodyRegion("thighs and knees", 75.0, 50.0, 220.0),
    BodyRegion("lower legs", 75.0, 60.0, 130.0),
)}
"""ISO/TS 15066:2016 Annex A, Tables A.2 (quasi-static limit) and A.3 (effective mass, spring constant)."""

DRAWN_REGIONS = ("hands and fingers", "lower arms and wrists", "upper arms and elbows", "chest", "abdomen",
                 "pelvis", "thighs and knees")
"""The regions a contact-dynamics set draws from (an arm at table height meets these)."""
CONTACT_KINDS = ("transient", "clamping")


@dataclass(frozen=True)
class HumanContact(ContactGeometry):
    """A body region met by a link at the arm's own speed; the force emerges in the plant.

    Parameters
    ----------
    link : int
        Link that meets the region, 1-based.
    region : str
        A key of :data:`BODY_REGIONS`.
    kind : str
        ``transient`` (the region's mass is free) or ``clamping`` (the region is held against a fixed
        surface).
    t_start : float
        When the link's point reaches the region's surface, s.
    duration : float
        How long the region stays in the link's way, s: a clamping contact is released after it; a
        transient one parts by itself (the link may meet the region again within it).
    d, angle_deg : float or None
        Planar arm: the point (m from the link's joint) and the force's direction in Oxz, degrees.
    point, direction : tuple of 3 float or None
        n-DoF robot: the point in the link's frame (m) and the force's world unit direction.
    """

    link: int
    region: str
    kind: str
    t_start: float
    duration: float
    d: float | None = None
    angle_deg: float | None = None
    point: tuple[float, float, float] | None = None
    direction: tuple[float, float, float] | None = None
    profile: str = "contact"
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        if self.region not in BODY_REGIONS:
            raise ValueError(f"unknown body region {self.region!r}; known: {', '.join(BODY_REGIONS)}")
        if self.kind not in CONTACT_KINDS:
            raise ValueError(f"unknown contact kind {self.kind!r}; known: {', '.join(CONTACT_KINDS)}")
        if not (self.duration > 0 and np.isfinite(self.t_start)):
            raise ValueError("a human contact needs a positive longest duration and a finite start")
        if (self.d is None) == (self.point is None):
            raise ValueError("a human contact needs either d and angle_deg (planar) or point and direction (3-D)")

    @property
    def body(self) -> BodyRegion:
        """The body region."""
        return BODY_REGIONS[self.region]

    def force(self, t: np.ndarray | float) -> np.ndarray:
        """Zero: the force emerges in the plant (:class:`ContactState`); shape ``np.shape(t) + (3,)``."""
        return np.zeros(np.shape(t) + (3,))

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        out: dict[str, object] = {"link": int(self.link), "region": self.region, "kind": self.kind,
                                  "t_start": self.t_start, "duration": self.duration, "profile": self.profile,
                                  "magnitude": self.magnitude, "body": self.body.to_dict()}
        if self.planar:
            out.update(d=self.d, angle_deg=self.angle_deg)
        else:
            out.update(point=list(self.point), direction=list(self.direction))  # type: ignore[arg-type]
        return out


class ContactState:
    """The spring contact of one :class:`HumanContact` during a run (advanced once per control tick).

    The penetration is delta = a - s, with a the link point's advance into the region along -u (u the
    force's direction on the link) since the contact began and s the region's surface displacement (its
    effective mass pushed by the force, semi-implicit Euler; zero when clamped); the force is K delta u
    while delta > 0, until the contact's duration ends.
    """

    def __init__(self, contact: HumanContact, dt: float) -> None:
        self.contact = contact
        self.dt = dt
        self.u = contact.unit_direction
        self.origin: np.ndarray | None = None
        self.s = 0.0
        self.v = 0.0
        self.done = False
        self.touched = False

    def force(self, t: float, point: np.ndarray) -> np.ndarray:
        """The force on the link at time ``t`` (s) with its contact point at world ``point`` (m); (3,), N."""
        c = self.contact
        if self.done or t < c.t_start - 1e-12:
            return np.zeros(3)
        if self.origin is None:
            self.origin = np.array(point, dtype=float)
        advance = float((self.origin - point) @ self.u)
        delta = advance - self.s
        if t >= c.t_start + c.duration:
            self.done = True  # released (clamping) or out of reach (transient)
            return np.zeros(3)
        if delta <= 0.0:
            return np.zeros(3)  # apart: the link may meet the region again while it is within reach
        self.touched = True
        magnitude = c.body.spring_n_per_m * delta
        if c.kind == "transient":
            self.v += self.dt * magnitude / c.body.effective_mass_kg
            self.s += self.dt * self.v
        return magnitude * self.u


__all__ = ["BODY_REGIONS", "BodyRegion", "CONTACT_KINDS", "ContactState", "DRAWN_REGIONS", "HumanContact",
           "TRANSIENT_FACTOR"]
