"""Exciting trajectories for calibration: what ``impactid excite`` writes and the bench's excitation runs use.

A band-limited Fourier series per joint (Swevers, Ganseman, Tukel, De Schutter and Van Brussel, "Optimal robot
excitation and identification", IEEE Trans. Robotics and Automation 13(5), 1997;
:class:`impactid.plant.trajectory.FourierTrajectory`): ``harmonics`` harmonics of a base frequency up to
``max_hz``, a whole number of periods in the requested duration, starting and ending at rest with zero
acceleration (sum_l a_il = 0, sum_l l b_il = 0).  The coefficients are chosen to minimize the condition number
of the regressor the calibration fits (:func:`impactid.calibration.base_parameters`' base columns, the rotor
inertia when the model carries one, viscous and Coulomb friction per joint; columns scaled to unit norm) at
points over one period.  Every candidate is scaled per joint into its limits (:class:`JointLimits`: position
box, velocity and acceleration), so the optimization itself is unconstrained: seeded random starts, then
L-BFGS-B on log10 of the condition number with a budget of evaluations.

The limits are the robot's documented ones where known (:data:`LIMITS`, with their source) and the URDF's
otherwise; a ``speed`` below 1 uses that fraction of the velocity and acceleration limits.  The position box
keeps :data:`MARGIN` from every joint limit and at most :data:`REACH` from the home pose (a trajectory that
sweeps whole joint ranges would hit the robot's own links or its table: this module checks no collisions; look
at the trajectory before running it).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from impactid.model.base import RobotModel
from impactid.plant.trajectory import FourierTrajectory

MARGIN = 0.2
"""Distance kept from every joint's position limit, rad."""
REACH = 1.2
"""Largest excursion of a joint from its home pose, rad."""
DEFAULT_MAX_HZ = 1.0
"""Highest harmonic of an n-DoF robot's trajectory, Hz (the planar arm: 0.5)."""
DEFAULT_VELOCITY = 2.0
"""rad/s, a joint velocity limit where neither :data:`LIMITS` nor the URDF gives one."""
DEFAULT_ACCELERATION = 5.0
"""rad/s^2, an acceleration limit where :data:`LIMITS` gives none (URDFs carry no acceleration limits)."""
POINTS = 100
"""Points over one period at which the regressor's condition number is evaluated."""
STARTS = 12
"""Seeded random starting points; the best two are refined."""
SAFETY = 0.99
"""Each joint is scaled to this fraction of its tightest limit (the peaks between the grid's points)."""

LIMITS: dict[str, dict[str, Any]] = {
    "panda": {"velocity": (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
              "acceleration": (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
              "source": "Franka Emika's documented Panda joint limits (velocity and acceleration)"},
    "ur10": {"velocity": (2.094, 2.094, 3.14, 3.14, 3.14, 3.14), "acceleration": (4.0,) * 6,
             "source": "velocity: Universal Robots' UR10 data sheet (120 deg/s base and shoulder, 180 deg/s the others); "
                       "acceleration: 4 rad/s^2, a conservative choice (the data sheet gives none)"},
    "ur5": {"velocity": (3.14,) * 6, "acceleration": (4.0,) * 6,
            "source": "velocity: Universal Robots' UR5 data sheet (180 deg/s); acceleration: 4 rad/s^2, a conservative "
                      "choice (the data sheet gives none)"},
    "planar3": {"velocity": (2.0,) * 3, "acceleration": (5.0,) * 3, "center": (0.3, 1.2, 0.0), "reach": (0.7, 0.6, 1.0),
                "source": "the paper's arm has no data sheet: 2 rad/s, 5 rad/s^2, q2 kept within [0.6, 1.8] rad (away "
                          "from the q2 = 0 singularity of Eq. 9)"},
}
"""Joint velocity and acceleration limits of the named robots, with their sources."""


class ExcitationError(ValueError):
    """An exciting trajectory that cannot be designed (one line naming the reason)."""


@dataclass(frozen=True)
class JointLimits:
    """Where an exciting trajectory may go, per joint (each (n,)).

    Attributes
    ----------
    lower, upper : numpy.ndarray
        The position box, rad.
    velocity, acceleration : numpy.ndarray
        rad/s and rad/s^2.
    source : str
        Where the figures come from.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    source: str

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist(), "velocity": self.velocity.tolist(),
                "acceleration": self.acceleration.tolist(), "source": self.source}


def joint_limits_for(spec: Any, model: RobotModel, speed: float = 1.0) -> JointLimits:
    """The limits of robot ``spec`` (see the module docstring); ``speed`` scales velocity and acceleration."""
    from impactid.model.files import joint_limits

    n = model.n_joints
    known = LIMITS.get(spec.name, {})
    lo, hi = joint_limits(model) if not spec.planar else (np.full(n, -np.pi), np.full(n, np.pi))
    home = np.asarray(known.get("center", spec.home_pose()), dtype=float)
    reach = np.asarray(known.get("reach", (REACH,) * n), dtype=float)
    lower = np.maximum(lo + MARGIN, home - reach)
    upper = np.minimum(hi - MARGIN, home + reach)
    if np.any(upper <= lower):
        bad = int(np.argmax(upper <= lower)) + 1
        raise ExcitationError(f"{spec.name}: joint {bad}'s home pose leaves no room within its limits")
    if "velocity" in known:
        velocity = np.asarray(known["velocity"], dtype=float)
        source = known["source"]
    else:
        urdf = np.asarray(getattr(model, "pin_model").velocityLimit, dtype=float) if hasattr(model, "pin_model") else np.zeros(n)
        velocity = np.where((urdf > 0) & (urdf < 1e3), np.minimum(urdf, 3.0), DEFAULT_VELOCITY)
        source = (f"velocity: the URDF's limits (at most 3 rad/s); acceleration: {DEFAULT_ACCELERATION:g} rad/s^2 (a "
                  "URDF gives none)")
    acceleration = np.asarray(known.get("acceleration", (DEFAULT_ACCELERATION,) * n), dtype=float)
    return JointLimits(lower, upper, speed * velocity, speed * acceleration, source)


@dataclass(frozen=True)
class ExcitationDesign:
    """A designed exciting trajectory and its figures.

    Attributes
    ----------
    robot : str
        The robot.
    trajectory : FourierTrajectory
        The motion.
    condition_number : float
        Of the fit's regressor along it (unit-norm columns).
    start_condition : float
        The best random start's, before refinement.
    limits : JointLimits
        The limits it keeps.
    evaluations : int
        Condition numbers computed.
    seed : int
        Seed of the starting points.
    """

    robot: str
    trajectory: FourierTrajectory
    condition_number: float
    start_condition: float
    limits: JointLimits
    evaluations: int
    seed: int

    def samples(self, rate_hz: float) -> tuple[np.ndarray, ...]:
        """t (N,) and q, q_dot, q_ddot (N, n) at ``rate_hz`` over the whole duration."""
        t = np.arange(self.n_samples(rate_hz)) / rate_hz
        return (t, *self.trajectory.evaluate(t))

    def n_samples(self, rate_hz: float) -> int:
        """Samples of the trajectory at ``rate_hz`` (both ends included)."""
        return int(math.floor(self.trajectory.duration * rate_hz + 1e-9)) + 1

    def peaks(self) -> dict[str, np.ndarray]:
        """Largest |q - home|, |q_dot| and |q_ddot| per joint along the trajectory, and the position range."""
        _, q, qd, qdd = self.samples(200.0)
        return {"q_min": q.min(axis=0), "q_max": q.max(axis=0), "qd": np.abs(qd).max(axis=0), "qdd": np.abs(qdd).max(axis=0)}

    def summary(self) -> list[str]:
        """What ``impactid excite`` prints."""
        tr, peaks = self.trajectory, self.peaks()
        lim = self.limits
        return [
            f"exciting trajectory for {self.robot}: {len(tr.a[0])} harmonics of {tr.base_hz:.4g} Hz (up to "
            f"{tr.base_hz * len(tr.a[0]):.3g} Hz), {tr.duration * tr.base_hz:.0f} period(s) in {tr.duration:g} s, at rest "
            "at both ends",
            f"  condition number of the calibration regressor along it: {self.condition_number:.3g} (best random start "
            f"{self.start_condition:.3g}; {self.evaluations} evaluations, seed {self.seed})",
            "  position range [rad]: " + ", ".join(f"{a:.2f}..{b:.2f}" for a, b in zip(peaks["q_min"], peaks["q_max"])),
            "  peak speed [rad/s]: " + " / ".join(f"{x:.2f}" for x in peaks["qd"]) + "  (limits "
            + " / ".join(f"{x:.2f}" for x in lim.velocity) + ")",
            "  peak acceleration [rad/s^2]: " + " / ".join(f"{x:.2f}" for x in peaks["qdd"]) + "  (limits "
            + " / ".join(f"{x:.2f}" for x in lim.acceleration) + ")",
            f"  limits: {lim.source}; the position box keeps {MARGIN:g} rad from the joint limits and "
            f"{REACH:g} rad from the home pose (no collision check: look at the motion before running it)",
        ]

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the metadata line of the trajectory file)."""
        return {"robot": self.robot, "trajectory": self.trajectory.to_dict(), "condition_number": self.condition_number,
                "start_condition": self.start_condition, "limits": self.limits.to_dict(), "evaluations": self.evaluations,
                "seed": self.seed, "method": "Fourier series (Swevers et al. 1997), condition number of the base "
                "regressor with rotor inertia and friction minimized by L-BFGS-B from seeded random starts"}

    def to_csv_bytes(self, rate_hz: float) -> bytes:
        """The trajectory file: a ``# impactid {json}`` metadata line, a header, t, q, q_dot, q_ddot per sample."""
        from impactid.io.csvtable import META_PREFIX

        t, q, qd, qdd = self.samples(rate_hz)
        n = q.shape[1]
        names = ["t"] + [f"{k}{j + 1}" for k in ("q", "qd", "qdd") for j in range(n)]
        rows = np.column_stack([t, q, qd, qdd])
        lines = [META_PREFIX + json.dumps({"robot": self.robot, "excitation": self.to_dict()}, sort_keys=True),
                 ",".join(names)]
        lines += [",".join(repr(float(v)) for v in row) for row in rows]
        return ("\n".join(lines) + "\n").encode()


def _coefficients(x: np.ndarray, n: int, harmonics: int) -> tuple[np.ndarray, np.ndarray]:
    """a, b (n, L) from free coordinates x (2 n L): sum_l a_l = 0 and sum_l l b_l = 0 by projection."""
    u, v = x.reshape(2, n, harmonics)
    a = u - u.mean(axis=1, keepdims=True)
    h = np.arange(1, harmonics + 1, dtype=float)
    b = v - np.outer(v @ h / (h @ h), h)
    return a, b


def _shapes(a: np.ndarray, b: np.ndarray, base_hz: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
    shape = FourierTrajectory(offset=(0.0,) * a.shape[0], a=tuple(map(tuple, a)), b=tuple(map(tuple, b)),
                              base_hz=base_hz, duration=1.0 / base_hz)
    return shape.evaluate(t)


def _scaled(x: np.ndarray, n: int, harmonics: int, base_hz: float, limits: JointLimits,
            dense: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, offset) of the trajectory with shape ``x``, each joint scaled to its tightest limit and centred in its
    position box."""
    a, b = _coefficients(x, n, harmonics)
    p, pd, pdd = _shapes(a, b, base_hz, dense)
    span = np.maximum(p.max(axis=0) - p.min(axis=0), 1e-12)
    scale = SAFETY * np.min(np.stack([(limits.upper - limits.lower) / span,
                                      limits.velocity / np.maximum(np.abs(pd).max(axis=0), 1e-12),
                                      limits.acceleration / np.maximum(np.abs(pdd).max(axis=0), 1e-12)]), axis=0)
    offset = 0.5 * (limits.lower + limits.upper) - scale * 0.5 * (p.max(axis=0) + p.min(axis=0))
    return a * scale[:, None], b * scale[:, None], offset


def _objective_matrix(model: RobotModel, columns: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                      armature: bool) -> np.ndarray:
    """The calibration regressor (N n, k) at states q, q_dot, q_ddot: base rigid-body (+ rotor inertia) columns,
    then viscous and Coulomb friction per joint."""
    n = q.shape[1]
    y = model.regressor(q, qd, qdd)
    if armature:
        y = np.concatenate([y, qdd[:, :, None] * np.eye(n)], axis=-1)
    y = y[..., columns]
    eye = np.eye(n)
    friction = np.concatenate([qd[:, :, None] * eye, np.tanh(qd / model.friction.smoothing)[:, :, None] * eye], axis=-1)
    return np.concatenate([y, friction], axis=-1).reshape(-1, y.shape[-1] + 2 * n)


def condition_number(matrix: np.ndarray) -> float:
    """Condition number of ``matrix`` with its columns scaled to unit norm (inf when a column is zero)."""
    norms = np.linalg.norm(matrix, axis=0)
    if np.any(norms <= 0):
        return float("inf")
    s = np.linalg.svd(matrix / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def design_excitation(spec: Any, model: RobotModel | None = None, *, duration_s: float = 10.0, harmonics: int = 5,
                      max_hz: float | None = None, speed: float = 1.0, seed: int = 0, budget: int = 1500,
                      points: int = POINTS) -> ExcitationDesign:
    """An exciting trajectory for robot ``spec`` (see the module docstring).

    Parameters
    ----------
    spec : RobotSpec
        The robot.
    model : RobotModel or None
        Its model (default: the nominal one): the regressor's structure.
    duration_s : float
        Length, s; rounded to a whole number of periods of the base frequency max_hz / harmonics.
    harmonics : int
        L, 1..20.
    max_hz : float or None
        Highest harmonic, Hz (default :data:`DEFAULT_MAX_HZ`, the planar arm half of it).
    speed : float
        Fraction (0, 1] of the velocity and acceleration limits.
    seed : int
        Seed of the random starting points.
    budget : int
        Condition numbers the refinement may compute (the bench uses a small one).
    points : int
        Points per period of the objective.

    Raises
    ------
    ExcitationError
        Options out of range, or limits that leave no room.
    """
    from scipy.optimize import minimize
    from threadpoolctl import threadpool_limits

    from impactid.calibration.fit import base_parameters
    from impactid.model import nominal_model

    if not (isinstance(harmonics, int) and 1 <= harmonics <= 20):
        raise ExcitationError(f"--harmonics must be 1..20, got {harmonics!r}")
    if not (math.isfinite(duration_s) and 1.0 <= duration_s <= 3600.0):
        raise ExcitationError(f"--duration must be 1..3600 s, got {duration_s!r}")
    if not (math.isfinite(speed) and 0 < speed <= 1):
        raise ExcitationError(f"--speed must be a fraction in (0, 1], got {speed!r}")
    if not (isinstance(budget, int) and budget >= 1):
        raise ExcitationError(f"the budget must be a positive number of evaluations, got {budget!r}")
    model = model or nominal_model(spec)
    top = max_hz if max_hz is not None else (0.5 * DEFAULT_MAX_HZ if spec.planar else DEFAULT_MAX_HZ)
    if not (math.isfinite(top) and 0 < top <= 10.0):
        raise ExcitationError(f"--max-hz must be in (0, 10] Hz, got {top!r}")
    periods = max(1, int(round(duration_s * top / harmonics)))
    base_hz = periods / duration_s
    limits = joint_limits_for(spec, model, speed)
    n = model.n_joints
    armature = model.supports_armature
    base = base_parameters(model, armature=armature)
    t_obj = np.arange(points) / (points * base_hz)
    dense = np.linspace(0.0, 1.0 / base_hz, 8 * points + 1)
    count = [0]

    def cost(x: np.ndarray) -> float:
        count[0] += 1
        a, b, offset = _scaled(x, n, harmonics, base_hz, limits, dense)
        tr = FourierTrajectory(offset=tuple(offset), a=tuple(map(tuple, a)), b=tuple(map(tuple, b)), base_hz=base_hz,
                               duration=1.0 / base_hz)
        q, qd, qdd = tr.evaluate(t_obj)
        value = condition_number(_objective_matrix(model, base.independent, q, qd, qdd, armature))
        return float(np.log10(value)) if np.isfinite(value) else 30.0

    rng = np.random.default_rng(seed)
    with threadpool_limits(limits=1):
        weights = 1.0 / np.arange(1, harmonics + 1)  # starting amplitudes fall with the harmonic
        candidates = [(rng.standard_normal((2, n, harmonics)) * weights).ravel() for _ in range(STARTS)]
        scored = sorted(((cost(x), k) for k, x in enumerate(candidates)))
        start_value = scored[0][0]
        best_x, best = candidates[scored[0][1]], scored[0][0]
        left = budget
        for _, k in scored[:2]:
            if left <= 0:
                break
            before = count[0]
            res = minimize(cost, candidates[k], method="L-BFGS-B", options={"maxfun": left, "maxiter": 10_000})
            left -= count[0] - before
            if res.fun < best:
                best_x, best = res.x, float(res.fun)
    a, b, offset = _scaled(best_x, n, harmonics, base_hz, limits, dense)
    trajectory = FourierTrajectory(offset=tuple(float(v) for v in offset), a=tuple(map(tuple, a.tolist())),
                                   b=tuple(map(tuple, b.tolist())), base_hz=float(base_hz), duration=float(periods / base_hz))
    return ExcitationDesign(robot=spec.name, trajectory=trajectory, condition_number=float(10**best),
                            start_condition=float(10**start_value), limits=limits, evaluations=count[0], seed=seed)


def read_trajectory(path: str | Path) -> FourierTrajectory:
    """The Fourier trajectory of a file ``impactid excite`` wrote (from its metadata line).

    Raises
    ------
    ExcitationError
        Not such a file (named).
    """
    from impactid.io.csvtable import TableError, read_table

    try:
        table = read_table(path)
    except TableError as exc:
        raise ExcitationError(f"--trajectory {path}: {exc}") from None
    design = table.meta.get("excitation") if isinstance(table.meta, dict) else None
    if not isinstance(design, dict) or "trajectory" not in design:
        raise ExcitationError(f"--trajectory {path}: not a trajectory written by impactid excite (no 'excitation' "
                              "metadata)")
    try:
        return FourierTrajectory.from_dict(design["trajectory"])
    except ValueError as exc:
        raise ExcitationError(f"--trajectory {path}: {exc}") from None


__all__ = ["ExcitationDesign", "ExcitationError", "JointLimits", "LIMITS", "condition_number", "design_excitation",
           "joint_limits_for", "read_trajectory"]
