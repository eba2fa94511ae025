"""Self-calibration: the dynamic parameters identified from collision-free motion, on any robot.

**Equations.**  The dynamics are linear in the rigid-body parameters phi (the planar arm's nine lumped
parameters, or Pinocchio's ten standard parameters per link), in a reflected rotor inertia per joint and
in most friction terms.  Noisy sensors and no measured acceleration call for a formulation without double
differentiation: the momentum increments of one semi-implicit step,

    Y(q[k], q_dot[k], (q_dot[k+1] - q_dot[k]) / dt) phi + A (q_dot[k+1] - q_dot[k]) / dt + tau_f(q_dot[k]) = tau_m[k],

averaged over short windows (only first differences of the velocity appear and they telescope, so the
velocity noise does not grow with the window).  On an ideal log of the semi-implicit plant the equations
are exact.

**Per-joint weights.**  Each joint's equations are weighted by that joint's own residual level (iterated:
fit, measure each joint's residual and its correlation from window to window, refit), so one poorly
modelled joint neither hides another joint's friction nor sets everyone's standard errors.  A window
residual that is correlated with the next (model error, not noise) counts as fewer independent equations:
its variance is inflated by (1 + rho) / (1 - rho), rho its lag-one correlation.

**Physically consistent links.**  A URDF robot's links are fitted in the log-Cholesky coordinates of their
pseudo-inertia (Rucker and Wensing, RA-L 2022; :mod:`impactid.calibration.inertia`) with scipy's
``least_squares``: every link the fit returns has a positive mass and a positive-definite inertia at its
centre of mass within the triangle inequality, so the model loads back and its inertia matrix is positive
definite at every pose.  The planar arm's lumped parameters keep positive inertias a_i and mass moments g_i
(bounds).  The result passes :func:`impactid.model.files.check_physical`, the loader's own check.

**A prior instead of refusals.**  The data do not determine every standard parameter (a link's mass never
shows alone; a short motion leaves whole directions unexcited).  The fit is the posterior mode under a
stated Gaussian prior centred on the nominal model (:class:`NominalUncertainty`: mass, centre of mass and
inertia uncertainty per link; friction and rotor inertia centred on zero with a spread from the joint's
torque): the directions the motion excites follow the data, the others stay near nominal.  For every
parameter the result gives its posterior interval, how far the data moved it (in prior standard
deviations) and the data's share of its information (1 - posterior variance / prior variance); the base
parameters (Gautier's QR reduction, :func:`base_parameters`) whose posterior spread is at most half the
prior's are what the data *determined*.

**Friction forms chosen by held-out error.**  ``fit="auto"`` fits each candidate friction form
(:mod:`impactid.calibration.friction`: viscous-Coulomb, + Stribeck, the Panda's sigmoid; each with or
without a position-dependent offset) on all but one contiguous fold of the data, scores it on the fold it
did not see (the residuals averaged over :data:`FLOOR_WINDOW_S`), and gives each joint the form with the lowest
held-out error, a richer form only where it beats the simpler significantly (:data:`SELECTION_Z`).

**The planar arm** is fitted in its physical coordinates a_i, g_i, l1, l2 (:data:`PLANAR_NAMES`; the lumped
b12 = g2 l1, b13 = g3 l1, b23 = g3 l2 follow), with the lengths' prior at a drawing's tolerance: Eq. (9) takes
l1 and l2 from the model, and 10 s of torques say less about them than the drawing does.  The planar arm's total mass,
which the base-wrench pipeline needs, is identified too when every log carries a base force sensor.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import scipy.linalg
from scipy.optimize import least_squares

from impactid.calibration import friction as fr
from impactid.calibration import inertia as li
from impactid.io.log import Log
from impactid.model.base import JointFriction, RobotModel
from impactid.util.signals import advanced, unfiltered

DEFAULT_WINDOW_S = 0.05
"""Averaging window of the fit, s."""
FLOOR_WINDOW_S = 0.2
"""Window of :func:`free_motion_floor`, s: long enough that white sensor noise averages out (its share is
~0.02 N m here on the realistic preset), leaving the model's systematic error."""
MAX_CONDITION = 1e4
"""Condition number (columns scaled to unit norm) of the base-parameter regressor above which the report
says the motion excites its parameters poorly (the prior then carries them; nothing is refused)."""
DETERMINED_RATIO = 0.5
"""A parameter is *determined* by the data when its posterior standard deviation is at most this fraction of
its prior one (the data's share of its information at least 75 %)."""
MAX_LOAD = 0.1
"""Largest plausible load-dependent friction coefficient (a gear losing 10 % of its torque to the load
term): the fit's bound."""
LOAD_AT_BOUND = 0.99
"""A load coefficient fitted at this fraction of :data:`MAX_LOAD` or more is the term soaking up rigid-body
model error (it scales with |tau_m|, as gravity does): it is left out, said so, and the rest refitted."""
MIN_WINDOWS = 10
"""Fewest collision-free windows a calibration accepts."""
MIN_SPEED = 0.01
"""rad/s: a joint whose speed never exceeds this does not move; its friction stays at the prior."""
SELECTION_Z = 2.0
"""``fit="auto"``: a richer friction form must lower a joint's held-out squared error by more than this many
standard errors of the paired difference (a relative margin would never pass where sensor noise dominates the
error, and always where it does not)."""
FOLDS = 3
"""``fit="auto"``: contiguous folds of each log for the held-out choice of the friction forms."""
RANK_TOLERANCE = 1e-8
"""Relative tolerance of the rank decision in the base-parameter QR."""
QUADRATURES = ("auto", "left", "midpoint")
LEFT_QUADRATURE_MAX_DT = 2e-3
"""``quadrature="auto"``: logs sampled at least this fast (s) use the left-point rule, slower ones the midpoint rule
(see :func:`calibrate`)."""
CHUNK_WINDOWS = 512
"""Windows per chunk of the regressor (memory stays bounded on long logs)."""
REWEIGHTINGS = 8
"""Most fits of the per-joint weighting loop."""
REWEIGHT_TOLERANCE = 0.05
"""The weighting loop stops when no joint's level changes by more than this fraction."""
SIGMA_FLOOR = 1e-7
"""Smallest residual level of a joint, relative to its torque scale (ideal data: the weights stay finite)."""
MAX_CORRELATION = 0.9
"""Largest lag-one correlation of the window residuals counted (a variance inflation of at most 19x)."""
SOLVER_FTOL = 1e-8
SOLVER_ROUND = 40
"""Evaluations per round of the constrained solve."""
SOLVER_ROUND_GAIN = 1e-6
"""A round of the solve that lowers the cost by less than this fraction of it ends the solve."""
"""Relative change of the cost at which the constrained solve stops (the last digits of a posterior mode
are far below its posterior spread)."""

FIT_MODES = ("all", "auto", "friction")
"""What :func:`calibrate` fits (see its ``fit`` parameter)."""
OFFSET_MODES = ("per-log", "common", "none")


class CalibrationError(ValueError):
    """The data cannot be used for a calibration (one-line message saying why)."""


@dataclass(frozen=True)
class NominalUncertainty:
    """The prior: how far the nominal model may be from the robot, one standard deviation.

    Parameters
    ----------
    mass_rel : float
        Of each link's mass, relative.
    com_m : float
        Of each link's centre of mass, m (each axis).
    inertia_rel : float
        Of each link's inertia at its centre of mass, relative to its largest principal moment (each entry).
    inertia_floor : float
        Added to the inertia's spread, kg m^2 (links whose nominal inertia is tiny).
    lumped_rel : float
        The planar arm: of its inertias a_i and mass moments g_i, relative.
    length_m : float
        The planar arm: of its link lengths l1, l2, m (a drawing's tolerance; Eq. (9) needs them).
    friction_share : float
        Friction levels (Coulomb, Stribeck, sigmoid, position offsets): a spread of this share of the joint's
        99th-percentile measured torque (at least :attr:`friction_floor`), centred on zero.
    friction_floor : float
        N m.
    armature_share : float
        Reflected rotor inertia: a spread of this share of the arm's largest nominal diagonal inertia
        max M_jj (the same for every joint), centred on zero, non-negative.
    """

    mass_rel: float = 0.3
    com_m: float = 0.03
    inertia_rel: float = 0.5
    inertia_floor: float = 1e-4
    lumped_rel: float = 0.1
    length_m: float = 0.005
    friction_share: float = 0.5
    friction_floor: float = 0.5
    armature_share: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise CalibrationError(f"the prior's {f.name} must be a positive number, got {value!r}")

    def scaled(self, factor: float) -> "NominalUncertainty":
        """Every spread times ``factor`` (a weaker prior for factor > 1)."""
        return NominalUncertainty(**{f.name: getattr(self, f.name) * factor for f in dataclasses.fields(self)})

    def to_dict(self) -> dict[str, float]:
        """Plain-data form."""
        return dataclasses.asdict(self)


# ------------------------------------------------------------------------------- base parameters
@dataclass(frozen=True)
class BaseParameters:
    """The structural reduction of a model's rigid-body parameters to base parameters.

    Attributes
    ----------
    independent : numpy.ndarray of int, shape (r,)
        Columns of the regressor kept (the leading standard parameter of each base parameter).
    dependent : numpy.ndarray of int, shape (p - r,)
        Columns expressed through the kept ones.
    combination : numpy.ndarray, shape (r, p - r)
        K with Y_D = Y_I K, so that beta = phi_I + K phi_D.
    names : tuple of str
        One name per base parameter: its leading parameter, with ``+...`` when it absorbs others.
    """

    independent: np.ndarray
    dependent: np.ndarray
    combination: np.ndarray
    names: tuple[str, ...]

    @property
    def matrix(self) -> np.ndarray:
        """The (r, p) matrix with beta = matrix @ phi."""
        p = self.independent.size + self.dependent.size
        out = np.zeros((self.independent.size, p))
        out[np.arange(self.independent.size), self.independent] = 1.0
        if self.dependent.size:
            out[:, self.dependent] = self.combination
        return out

    def reduce(self, phi: np.ndarray) -> np.ndarray:
        """beta from a full parameter vector phi (p,)."""
        return phi[self.independent] + self.combination @ phi[self.dependent]

    def expand(self, beta: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """A full parameter vector whose base parameters are ``beta``: the dependent columns keep the
        ``reference`` values (p,) and the independent ones take ``beta - K phi_D`` (not physical link by link
        in general: :func:`calibrate` fits consistent links instead)."""
        out = np.array(reference, dtype=float)
        out[self.independent] = beta - self.combination @ out[self.dependent]
        return out


def base_parameters(model: RobotModel, samples: int = 60, seed: int = 0, armature: bool = False) -> BaseParameters:
    """Base parameters of ``model`` from its regressor at seeded random states (QR with column pivoting);
    with ``armature``, over the rigid-body parameters followed by a reflected rotor inertia per joint
    (``arm1``..: a joint's rotor inertia merges with its link's inertia about the joint's axis when that enters
    M_kk alone -- joint 1 always; joint 2 when it is perpendicular to joint 1, as on the Panda and the UR arms)."""
    rng = np.random.default_rng(seed)
    n = model.n_joints
    q = rng.uniform(-np.pi, np.pi, (samples, n))
    qd = rng.uniform(-2.0, 2.0, (samples, n))
    qdd = rng.uniform(-5.0, 5.0, (samples, n))
    y = model.regressor(q, qd, qdd)
    names = tuple(model.parameter_names)
    if armature:
        y = np.concatenate([y, qdd[:, :, None] * np.eye(n)], axis=-1)
        names = names + tuple(f"arm{j + 1}" for j in range(n))
    y = y.reshape(samples * n, -1)
    norms = np.linalg.norm(y, axis=0)
    active = norms > RANK_TOLERANCE * max(norms.max(), 1e-300)
    scaled = np.where(active, y / np.where(active, norms, 1.0), 0.0)
    _, r_mat, perm = scipy.linalg.qr(scaled, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r_mat))
    rank = int(np.sum(diag > RANK_TOLERANCE * diag[0]))
    independent = np.sort(perm[:rank])
    dependent = np.array(sorted(set(range(y.shape[1])) - set(independent.tolist())), dtype=np.int64)
    if dependent.size:
        combination = np.linalg.lstsq(y[:, independent], y[:, dependent], rcond=None)[0]
        combination[np.abs(combination) < 1e-10] = 0.0
    else:
        combination = np.zeros((rank, 0))
    labels = tuple(names[i] + ("+..." if combination[j].any() else "") for j, i in enumerate(independent))
    return BaseParameters(independent=independent, dependent=dependent, combination=combination, names=labels)


# ------------------------------------------------------------------------------------------ result
@dataclass(frozen=True)
class CalibrationResult:
    """An identified model and how well the data determined it.

    Attributes
    ----------
    model : RobotModel
        The calibrated model (``source="calibrated"``), physically consistent.
    names : tuple of str
        Every fitted quantity: rigid-body parameters (standard per link, or the planar arm's lumped ones),
        ``arm{j}`` (reflected rotor inertia), friction coefficients (``fv{j}``, ``fc{j}``, ``fs{j}``, ``vs{j}``,
        ``phi1_{j}`` ..., ``pa{j}``, ``pb{j}``, ``fl{j}``, ``off{j}``), then ``bias{j}@log{k}`` (per-log sensor bias,
        not kept in the model).
    values, std_errors : numpy.ndarray, shape (p,)
        Posterior mode and posterior standard deviation of each (NaN where not fitted).
    nominal_values, prior_std : numpy.ndarray, shape (p,)
        The prior's mean and standard deviation (inf: no prior, the data alone).
    fit_rms_nm : float
        RMS of the fit residual, as a mean torque over each window, N m.
    joint_rms_nm : numpy.ndarray, shape (n,)
        The same per joint.
    joint_sigma_nm : numpy.ndarray, shape (n,)
        Each joint's residual level used as its weight (inflated for the residual's correlation), N m.
    condition_number : float
        Of the base-parameter regressor (with the friction columns), columns scaled to unit norm.
    n_windows, n_samples : int
        Windows (each gives one equation per joint) and samples used.
    total_mass_kg : float or None
        The identified total mass, when the logs had a base sensor (planar arm; else the nominal one is kept).
    kept_nominal : tuple of str
        Parameters the data did not determine (posterior spread above :data:`DETERMINED_RATIO` of the prior's):
        they stay near their prior.
    fit : str
        The ``fit`` mode used.
    base_names : tuple of str
        Base parameters (rigid body).
    base_values, base_std, base_prior_std : numpy.ndarray, shape (r,)
        Their posterior mode, posterior and prior standard deviations.
    friction_forms : tuple of str
        The friction form of each joint (:mod:`impactid.calibration.friction`).
    selection : dict
        ``fit="auto"``: the held-out error per joint (N m) of every candidate form.
    weak : tuple of str
        Joints that do not move in the data (their friction stays at the prior).
    fit_time_s : float
        Wall time of the fit, s.
    uncertainty : NominalUncertainty
        The prior used.
    validation : Validation or None
        Held-out floors, nominal against calibrated (:mod:`impactid.calibration.validate`; set by
        :func:`impactid.api.calibrate`).
    notes : tuple of str
        What the fit left out, and why (a load term that reached its bound).
    """

    model: RobotModel
    names: tuple[str, ...]
    values: np.ndarray
    std_errors: np.ndarray
    fit_rms_nm: float
    condition_number: float
    n_windows: int
    n_samples: int
    total_mass_kg: float | None = None
    nominal_values: np.ndarray | None = None
    kept_nominal: tuple[str, ...] = ()
    fit: str = "all"
    prior_std: np.ndarray | None = None
    joint_rms_nm: np.ndarray | None = None
    joint_sigma_nm: np.ndarray | None = None
    base_names: tuple[str, ...] = ()
    base_values: np.ndarray | None = None
    base_std: np.ndarray | None = None
    base_prior_std: np.ndarray | None = None
    friction_forms: tuple[str, ...] = ()
    selection: dict[str, Any] = field(default_factory=dict)
    weak: tuple[str, ...] = ()
    fit_time_s: float = 0.0
    uncertainty: NominalUncertainty = field(default_factory=NominalUncertainty)
    validation: Any = None
    notes: tuple[str, ...] = ()

    def interval(self, name: str, level: float = 0.95) -> tuple[float, float]:
        """The posterior interval of parameter ``name`` (Gaussian, ``level`` two-sided)."""
        from scipy.stats import norm

        i = self.names.index(name)
        z = float(norm.ppf(0.5 + level / 2))
        return float(self.values[i] - z * self.std_errors[i]), float(self.values[i] + z * self.std_errors[i])

    @property
    def data_share(self) -> np.ndarray:
        """1 - posterior variance / prior variance per parameter (1 where there is no prior)."""
        prior = np.asarray(self.prior_std, dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            share = 1.0 - np.square(self.std_errors / prior)
        return np.where(np.isfinite(prior), np.clip(share, 0.0, 1.0), 1.0)

    @property
    def moved(self) -> np.ndarray:
        """How far the data moved each parameter from the prior's mean, in prior standard deviations (NaN
        where there is no prior)."""
        prior = np.asarray(self.prior_std, dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(np.isfinite(prior), (self.values - self.nominal_values) / prior, np.nan)

    @property
    def base_determined(self) -> np.ndarray:
        """Which base parameters the data determined (posterior spread <= DETERMINED_RATIO x prior's)."""
        if self.base_std is None or self.base_prior_std is None:
            return np.zeros(0, dtype=bool)
        return self.base_std <= DETERMINED_RATIO * self.base_prior_std

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly report (the ``calibration`` block of model.json)."""
        def clean(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        share, moved = self.data_share, self.moved
        params = {}
        for i, name in enumerate(self.names):
            lo, hi = self.interval(name)
            params[name] = {"value": clean(self.values[i]), "std": clean(self.std_errors[i]),
                            "interval95": [clean(lo), clean(hi)], "prior_mean": clean(self.nominal_values[i]),
                            "prior_std": clean(self.prior_std[i]), "moved_prior_sd": clean(moved[i]),
                            "data_share": clean(share[i])}
        base = None
        if self.base_values is not None:
            det = self.base_determined
            base = {name: {"value": clean(v), "std": clean(s), "prior_std": clean(p), "determined": bool(d)}
                    for name, v, s, p, d in zip(self.base_names, self.base_values, self.base_std, self.base_prior_std, det)}
        return {
            "parameters": {k: v["value"] for k, v in params.items()},
            "std_errors": {k: v["std"] for k, v in params.items()},
            "posterior": params,
            "base_parameters": base,
            "base_determined": int(self.base_determined.sum()),
            "base_count": len(self.base_names),
            "fit": self.fit,
            "kept_nominal": list(self.kept_nominal),
            "friction_forms": list(self.friction_forms),
            "friction_selection": self.selection,
            "not_moving": list(self.weak),
            "fit_rms_nm": self.fit_rms_nm,
            "joint_rms_nm": None if self.joint_rms_nm is None else [float(x) for x in self.joint_rms_nm],
            "joint_sigma_nm": None if self.joint_sigma_nm is None else [float(x) for x in self.joint_sigma_nm],
            "condition_number": clean(self.condition_number),
            "n_windows": self.n_windows,
            "n_samples": self.n_samples,
            "total_mass_kg": self.total_mass_kg,
            "fit_time_s": round(self.fit_time_s, 3),
            "prior": self.uncertainty.to_dict(),
            "validation": None if self.validation is None else self.validation.to_dict(),
            "notes": list(self.notes),
        }


# ------------------------------------------------------------------------------------------ data
@dataclass
class _Block:
    """One log's usable windows (means over each window of every term the fit needs)."""

    a: np.ndarray          # (W, n, p) mean rigid-body regressor
    tau: np.ndarray        # (W, n) mean measured torque
    qdd: np.ndarray        # (W, n) mean acceleration (armature)
    load: np.ndarray       # (W, n) mean |tau| tanh(qd / s)
    features: list         # per joint: friction.Features
    log: int               # index of the log (per-log bias)
    samples: int


def _usable(log: Log) -> np.ndarray:
    """Increments k = 1..N-1 whose both samples are contact-free (all, for a log without truth)."""
    if log.has_truth:
        free = log.contact_link == 0
        return free[:-1] & free[1:]
    return np.ones(log.n_samples - 1, dtype=bool)


def _block(log: Log, model: RobotModel, window: int, smoothing: float, index: int, midpoint: bool) -> _Block | None:
    """The windows of one log's collision-free stretches (each increment's terms at its left sample, or at the
    midpoint of its two samples)."""
    n = log.n_joints
    usable = _usable(log)
    n_win = usable.size // window
    p = len(model.parameter_names)
    if n_win == 0:
        return None
    ok = usable[:n_win * window].reshape(n_win, window).all(axis=1)
    if not ok.any():
        return None
    dt = log.dt
    a_parts, tau_parts, qdd_parts, load_parts, v_parts, sin_parts, cos_parts = [], [], [], [], [], [], []
    for w0 in range(0, n_win, CHUNK_WINDOWS):
        w1 = min(w0 + CHUNK_WINDOWS, n_win)
        keep = ok[w0:w1]
        if not keep.any():
            continue
        lo, hi = w0 * window, w1 * window  # increments lo..hi-1 use samples lo..hi
        qdd = (log.qd[lo + 1:hi + 1] - log.qd[lo:hi]) / dt
        if midpoint:
            q0, qd0 = 0.5 * (log.q[lo:hi] + log.q[lo + 1:hi + 1]), 0.5 * (log.qd[lo:hi] + log.qd[lo + 1:hi + 1])
            tau = 0.5 * (log.tau_m[lo:hi] + log.tau_m[lo + 1:hi + 1])
        else:
            q0, qd0, tau = log.q[lo:hi], log.qd[lo:hi], log.tau_m[lo:hi]
        count = w1 - w0
        shape = (count, window, n)
        y = model.regressor(q0, qd0, qdd)
        a_parts.append(y.reshape(count, window, n, p).mean(axis=1)[keep])
        tau_parts.append(tau.reshape(shape).mean(axis=1)[keep])
        qdd_parts.append(qdd.reshape(shape).mean(axis=1)[keep])
        load_parts.append((np.abs(tau) * np.tanh(qd0 / smoothing)).reshape(shape).mean(axis=1)[keep])
        v_parts.append(qd0.reshape(shape)[keep])
        sin_parts.append(np.sin(q0).reshape(shape).mean(axis=1)[keep])
        cos_parts.append(np.cos(q0).reshape(shape).mean(axis=1)[keep])
    v = np.concatenate(v_parts)
    sin, cos = np.concatenate(sin_parts), np.concatenate(cos_parts)
    features = [fr.Features(v[:, :, j], v[:, :, j].mean(axis=1), np.tanh(v[:, :, j] / smoothing).mean(axis=1),
                            sin[:, j], cos[:, j], smoothing) for j in range(n)]
    return _Block(a=np.concatenate(a_parts), tau=np.concatenate(tau_parts), qdd=np.concatenate(qdd_parts),
                  load=np.concatenate(load_parts), features=features, log=index, samples=int(ok.sum()) * window)


# --------------------------------------------------------------------------------------- priors
PLANAR_NAMES = ("a1", "a2", "a3", "g1", "g2", "g3", "l1", "l2")
"""The planar arm's physical coordinates: inertias, mass moments and the two link lengths Eq. (9) needs.  The
lumped parameters follow as b12 = g2 l1, b13 = g3 l1, b23 = g3 l2 (links with their centres of mass on their
axes, the paper's arm), so a fit in these coordinates keeps the lumped set consistent with one arm."""


def _planar_start(model: RobotModel) -> np.ndarray:
    theta = model.parameters()
    return np.array([*theta[[0, 1, 2, 6, 7, 8]], *model.lengths[:2]])  # type: ignore[attr-defined]


def _planar_phi(x: np.ndarray) -> np.ndarray:
    a1, a2, a3, g1, g2, g3, l1, l2 = x
    return np.array([a1, a2, a3, g2 * l1, g3 * l1, g3 * l2, g1, g2, g3])


def _planar_jacobian(x: np.ndarray) -> np.ndarray:
    _, _, _, _, g2, g3, l1, l2 = x
    jac = np.zeros((9, 8))
    jac[0, 0] = jac[1, 1] = jac[2, 2] = jac[6, 3] = jac[7, 4] = jac[8, 5] = 1.0
    jac[3, 4], jac[3, 6] = l1, g2
    jac[4, 5], jac[4, 6] = l1, g3
    jac[5, 5], jac[5, 7] = l2, g3
    return jac


def _rigid_prior(model: RobotModel, u: NominalUncertainty) -> np.ndarray:
    """Prior standard deviation of each rigid-body coordinate (see :class:`NominalUncertainty`): the planar
    arm's :data:`PLANAR_NAMES`, a URDF robot's standard parameters."""
    if model.planar:
        x = _planar_start(model)
        return np.concatenate([u.lumped_rel * np.abs(x[:6]) + 1e-6, [u.length_m, u.length_m]])
    phi = model.parameters()
    out = np.empty_like(phi)
    for k, row in enumerate(phi.reshape(-1, 10)):
        m = max(row[0], 1e-6)
        c = row[1:4] / m
        inertia = np.zeros((3, 3))
        for idx, (i, j) in enumerate(li._PIN_I):
            inertia[i, j] = inertia[j, i] = row[4 + idx]
        shift = m * (c @ c * np.eye(3) - np.outer(c, c))
        central = inertia - shift
        lam = max(np.linalg.eigvalsh(central).max(), 0.0)
        s = np.empty(10)
        s[0] = u.mass_rel * m
        s[1:4] = np.sqrt((u.mass_rel * m * c) ** 2 + (m * u.com_m) ** 2)
        spread = u.inertia_rel * lam + u.inertia_floor
        for idx, (i, j) in enumerate(li._PIN_I):
            s[4 + idx] = math.sqrt(spread**2 + (u.mass_rel * shift[i, j]) ** 2 + (2 * m * np.linalg.norm(c) * u.com_m) ** 2
                                   + (m * u.com_m**2) ** 2)
        out[10 * k:10 * k + 10] = s
    return out


# ---------------------------------------------------------------------------------------- layout
@dataclass
class _Layout:
    """Where each quantity sits in the fit's vector, with bounds and the prior."""

    names: list[str]
    lower: list[float]
    upper: list[float]
    mean: list[float]
    std: list[float]
    x0: list[float]

    def add(self, names: Sequence[str], lower: Any, upper: Any, mean: Any, std: Any, x0: Any) -> slice:
        start = len(self.names)
        k = len(names)
        self.names.extend(names)
        for target, value in ((self.lower, lower), (self.upper, upper), (self.mean, mean), (self.std, std), (self.x0, x0)):
            target.extend(np.broadcast_to(np.asarray(value, dtype=float), (k,)).tolist())
        return slice(start, start + k)


def _friction_names(j: int, form: fr.JointForm) -> list[str]:
    out = []
    for kind in form.kinds():
        out.append(f"{kind}_{j + 1}" if kind.startswith("phi") else f"{kind}{j + 1}")
    return out


class _Problem:
    """The posterior-mode problem: residuals (data rows weighted per joint, prior rows) and their Jacobian."""

    def __init__(self, blocks: list[_Block], nominal: RobotModel, *, rigid: bool, armature: bool,
                 forms: Sequence[fr.JointForm], load: bool, common: bool, per_log: bool, n_logs: int,
                 uncertainty: NominalUncertainty, torque_scale: np.ndarray, speed_scale: np.ndarray,
                 moving: np.ndarray, fixed: list[np.ndarray] | None = None) -> None:
        # load: False, True, or one bool per joint (the joints that get a load-dependent friction term)
        if fixed is not None and (rigid or armature):
            raise ValueError("a problem with a fixed rigid-body part fits neither the rigid body nor the armature")
        self.blocks = blocks
        self.fixed = fixed
        self.nominal = nominal
        n = self.n = nominal.n_joints
        self.rigid = rigid
        self.planar = nominal.planar
        self.phi_nominal = nominal.parameters()
        self.forms = list(forms)
        layout = _Layout([], [], [], [], [], [])
        self.rb = slice(0, 0)
        self.rb_names: list[str] = list(nominal.parameter_names)
        self.rb_prior = _rigid_prior(nominal, uncertainty)
        if rigid:
            if self.planar:
                start = _planar_start(nominal)
                lower = 1e-3 * np.abs(start)
                self.rb = layout.add(PLANAR_NAMES, lower, np.inf, start, self.rb_prior, np.maximum(start, lower))
            else:
                theta = li.from_parameters(self.phi_nominal.reshape(-1, 10)).ravel()
                names = [f"{t}_{k // 10 + 1}" for k, t in enumerate(li.THETA_NAMES * n)]
                lower, upper = np.tile(li.LOWER, n), np.tile(li.UPPER, n)
                self.rb = layout.add(names, lower, upper, 0.0, np.inf, np.clip(theta, lower, upper))
        self.arm = slice(0, 0)
        if armature:
            # a gear's reflected rotor inertia can exceed its own link's inertia many times (the real UR10's wrist:
            # 1.2 kg m^2 against M_44 <= 0.013): every joint's spread is the arm's largest diagonal inertia
            top = float(np.diagonal(nominal.mass_matrix(_poses(nominal, 50)), axis1=-2, axis2=-1).max())
            self.arm = layout.add([f"arm{j + 1}" for j in range(n)], 0.0, np.inf, 0.0,
                                  uncertainty.armature_share * top, 1e-6 * top)
        self.fric: list[slice] = []
        for j, form in enumerate(self.forms):
            if form is None:
                self.fric.append(slice(0, 0))
                continue
            lo, hi = fr.bounds(form)
            mean, std = fr.prior(form, float(torque_scale[j]), float(speed_scale[j]))
            self.fric.append(layout.add(_friction_names(j, form), lo, hi, mean, std, fr.start(form, 1e-6, 1e-6)))
        mask = np.broadcast_to(np.asarray(load, dtype=bool), (n,))
        self.load_joints = np.flatnonzero(mask)
        self.load = layout.add([f"fl{j + 1}" for j in self.load_joints], 0.0, MAX_LOAD, 0.0, 0.05, 1e-6) \
            if self.load_joints.size else slice(0, 0)
        self.off = layout.add([f"off{j + 1}" for j in range(n)], -np.inf, np.inf, 0.0, np.inf, 0.0) if common else slice(0, 0)
        self.bias = slice(0, 0)
        if per_log:
            self.bias = layout.add([f"bias{j + 1}@log{k + 1}" for k in range(n_logs) for j in range(n)],
                                   -np.inf, np.inf, 0.0, np.inf, 0.0)
        self.layout = layout
        self.names = layout.names
        self.lower, self.upper = np.array(layout.lower), np.array(layout.upper)
        self.mean, self.std = np.array(layout.mean), np.array(layout.std)
        self.x0 = np.clip(np.array(layout.x0), self.lower, self.upper)
        self.has_prior = np.isfinite(self.std)
        self.moving = moving
        self.sigma = np.ones(n)
        self.sigma_floor = SIGMA_FLOOR * np.asarray(torque_scale, dtype=float)
        self.select(None)

    # -------------------------------------------------------------------- rows
    def select(self, rows: list[np.ndarray] | None) -> None:
        """Use windows ``rows`` of each block (None: all)."""
        self.rows = [np.arange(b.tau.shape[0]) if rows is None else rows[i] for i, b in enumerate(self.blocks)]
        self.parts = []
        for b, r in zip(self.blocks, self.rows):
            part = dict(a=b.a[r], tau=b.tau[r], qdd=b.qdd[r], load=b.load[r], features=[f.take(r) for f in b.features],
                        log=b.log)
            if self.fixed is not None:
                part["fixed"] = self.fixed[len(self.parts)][r]
            self.parts.append(part)
        self.n_rows = sum(len(r) for r in self.rows)

    # ------------------------------------------------------------------ values
    def phi(self, x: np.ndarray) -> np.ndarray:
        """Rigid-body parameters at ``x``."""
        if not self.rigid:
            return self.phi_nominal
        if self.planar:
            return _planar_phi(x[self.rb])
        return li.to_parameters(x[self.rb].reshape(-1, 10)).ravel()

    def phi_jacobian(self, x: np.ndarray) -> np.ndarray | None:
        """d phi / d (rigid-body coordinates), (p, k)."""
        if not self.rigid:
            return None
        if self.planar:
            return _planar_jacobian(x[self.rb])
        return scipy.linalg.block_diag(*li.jacobian(x[self.rb].reshape(-1, 10)))

    def prediction(self, x: np.ndarray, part: dict[str, Any]) -> np.ndarray:
        """Modelled window-mean torque (W, n) of one block's selected windows."""
        out = self.known(x, part)
        for j, form in enumerate(self.forms):
            if form is not None:
                out[:, j] += fr.evaluate(form, x[self.fric[j]], part["features"][j])[0]
        if self.load.stop > self.load.start:
            out[:, self.load_joints] += part["load"][:, self.load_joints] * x[self.load]
        if self.off.stop > self.off.start:
            out = out + x[self.off]
        if self.bias.stop > self.bias.start:
            k = part["log"]
            out = out + x[self.bias][k * self.n:(k + 1) * self.n]
        return out

    def known(self, x: np.ndarray, part: dict[str, Any]) -> np.ndarray:
        """The rigid-body and rotor-inertia part of the modelled torque (W, n) (the fixed part, when given)."""
        if "fixed" in part:
            return part["fixed"].copy()
        out = np.einsum("wjp,p->wj", part["a"], self.phi(x))
        if self.arm.stop > self.arm.start:
            out = out + part["qdd"] * x[self.arm]
        return out

    def data_residual(self, x: np.ndarray) -> np.ndarray:
        """Unweighted window residuals tau - model (rows, n), N m."""
        return np.concatenate([p["tau"] - self.prediction(x, p) for p in self.parts])

    def residual(self, x: np.ndarray) -> np.ndarray:
        data = (self.data_residual(x) / self.sigma).ravel()
        prior_x = self.phi(x) - self.phi_nominal if (self.rigid and not self.planar) else None
        rows = [data]
        if prior_x is not None:
            rows.append(prior_x / self.rb_prior)
        rows.append((x[self.has_prior] - self.mean[self.has_prior]) / self.std[self.has_prior])
        return np.concatenate(rows)

    def _data_jacobian(self, x: np.ndarray, phi_space: bool) -> np.ndarray:
        """d(window residual)/d(variables), rows (rows * n), one column per variable (rigid-body columns in
        phi when ``phi_space``)."""
        n, p = self.n, len(self.rb_names)
        width = len(self.names)
        out = []
        g = None if (phi_space and not self.planar) else self.phi_jacobian(x)
        for part in self.parts:
            w = part["tau"].shape[0]
            jac = np.zeros((w, n, width))
            if self.rigid:
                a = part["a"]
                jac[:, :, self.rb] = -(a if g is None else a @ g)
            if self.arm.stop > self.arm.start:
                idx = np.arange(self.arm.start, self.arm.stop)
                jac[:, np.arange(n), idx] = -part["qdd"]
            for j, form in enumerate(self.forms):
                if form is not None:
                    jac[:, j, self.fric[j]] = -fr.evaluate(form, x[self.fric[j]], part["features"][j])[1]
            if self.load.stop > self.load.start:
                jac[:, self.load_joints, np.arange(self.load.start, self.load.stop)] = -part["load"][:, self.load_joints]
            if self.off.stop > self.off.start:
                jac[:, np.arange(n), np.arange(self.off.start, self.off.stop)] = -1.0
            if self.bias.stop > self.bias.start:
                k = part["log"]
                jac[:, np.arange(n), self.bias.start + k * n + np.arange(n)] = -1.0
            out.append(jac)
        return np.concatenate(out).reshape(-1, width) if out else np.zeros((0, width))

    def jacobian(self, x: np.ndarray, phi_space: bool = False) -> np.ndarray:
        """d residual / d variables (a URDF robot's rigid-body columns in phi when ``phi_space``)."""
        data = self._data_jacobian(x, phi_space=phi_space) / np.tile(self.sigma, self.n_rows)[:, None]
        rows = [data]
        if self.rigid and not self.planar:
            g = np.eye(len(self.rb_names)) if phi_space else self.phi_jacobian(x)
            block = np.zeros((g.shape[0], len(self.names)))
            block[:, self.rb] = g / self.rb_prior[:, None]
            rows.append(block)
        prior = np.zeros((int(self.has_prior.sum()), len(self.names)))
        prior[np.arange(prior.shape[0]), np.flatnonzero(self.has_prior)] = 1.0 / self.std[self.has_prior]
        rows.append(prior)
        return np.concatenate(rows)

    # ----------------------------------------------------------------- solve
    def linear_step(self, x: np.ndarray) -> np.ndarray:
        """A Gauss-Newton step from ``x`` taken in phi space (where the data are linear in the rigid body),
        then made feasible: each link's pseudo-inertia with its eigenvalues raised to a small positive floor,
        the other quantities clipped to their bounds.  A start from which the constrained solve has little
        left to do (none at all when the unconstrained posterior mode is already consistent)."""
        jac = self.jacobian(x, phi_space=True)
        r = self.residual(x)
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        out = x + step
        if self.rigid and not self.planar:
            phi = self.phi(x) + step[self.rb]
            pseudo = li.pseudo_inertia(phi.reshape(-1, 10))
            evals, evecs = np.linalg.eigh(pseudo)
            floor = 1e-6 * np.abs(evals).max(axis=-1, keepdims=True)
            pseudo = (evecs * np.maximum(evals, floor)[..., None, :]) @ np.swapaxes(evecs, -1, -2)
            out[self.rb] = li.from_parameters(li.parameters_of(pseudo)).ravel()
        return np.clip(out, self.lower, self.upper)

    def solve(self, x0: np.ndarray | None = None, max_nfev: int = 200) -> np.ndarray:
        """The posterior mode from ``x0`` (default the nominal start): a feasible Gauss-Newton step in phi
        space, then scipy's trust-region reflective least squares in the consistent coordinates."""
        x0 = self.x0 if x0 is None else x0
        x0 = np.clip(x0, self.lower, self.upper)
        start = self.linear_step(x0)
        if np.sum(self.residual(start) ** 2) > np.sum(self.residual(x0) ** 2):
            start = x0
        # in rounds: a posterior mode on the boundary of the physical set (a link the data would make thinner than
        # MIN_THICKNESS_M) is crawled along for many evaluations that change nothing; stop when a round gains
        # less than SOLVER_ROUND_GAIN of the cost
        x, cost = start, 0.5 * float(np.sum(self.residual(start) ** 2))
        left = max_nfev
        while left > 0:
            sol = least_squares(self.residual, x, jac=self.jacobian, bounds=(self.lower, self.upper), method="trf",
                                x_scale="jac", max_nfev=min(SOLVER_ROUND, left), xtol=1e-9, ftol=SOLVER_FTOL, gtol=1e-10)
            left -= max(int(sol.nfev), 1)
            gain = cost - float(sol.cost)
            x, cost = sol.x, float(sol.cost)
            if sol.status != 0 or gain < SOLVER_ROUND_GAIN * cost:
                break
        return x

    def posterior(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
        """(values, covariance, prior mean, prior std, names): a URDF robot's rigid body in standard parameters,
        the planar arm's in :data:`PLANAR_NAMES`, the rest as fitted (linearized at ``x``)."""
        data = self._data_jacobian(x, phi_space=True) / np.tile(self.sigma, self.n_rows)[:, None]
        mean, std = self.mean.copy(), self.std.copy()
        values = x.copy()
        names = list(self.names)
        if self.rigid and not self.planar:
            mean[self.rb], std[self.rb] = self.phi_nominal, self.rb_prior
            values[self.rb] = self.phi(x)
            names[self.rb] = self.rb_names
        info = data.T @ data
        has = np.isfinite(std)
        info[np.flatnonzero(has), np.flatnonzero(has)] += 1.0 / std[has] ** 2
        try:
            cov = np.linalg.inv(info)
            if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) < 0):
                raise np.linalg.LinAlgError
        except np.linalg.LinAlgError:
            evals, evecs = np.linalg.eigh(info)
            inv = np.where(evals > 1e-12 * evals.max(), 1.0 / np.maximum(evals, 1e-300), np.inf)
            cov = (evecs * np.where(np.isfinite(inv), inv, 0.0)) @ evecs.T
            dead = np.abs(evecs[:, ~np.isfinite(inv)]).max(axis=1) > 1e-6 if (~np.isfinite(inv)).any() else np.zeros(len(x), bool)
            cov[dead, dead] = np.inf
        return values, cov, mean, std, names

    def reweight(self, x: np.ndarray, n_eff: float) -> tuple[np.ndarray, np.ndarray]:
        """Each joint's residual level (rms, dof-corrected) and the weight level inflated for correlation."""
        rms_parts, rho_num, rho_den = [], np.zeros(self.n), np.zeros(self.n)
        for part in self.parts:
            r = part["tau"] - self.prediction(x, part)
            rms_parts.append(r)
            if r.shape[0] > 1:
                rho_num += np.sum(r[1:] * r[:-1], axis=0)
                rho_den += np.sum(r * r, axis=0)
        r = np.concatenate(rms_parts)
        dof = max(r.shape[0] - n_eff / self.n, 1.0)
        rms = np.sqrt(np.sum(r**2, axis=0) / dof)
        rho = np.clip(rho_num / np.maximum(rho_den, 1e-300), 0.0, MAX_CORRELATION)
        level = rms * np.sqrt((1 + rho) / (1 - rho))
        return rms, np.maximum(level, self.sigma_floor)


def _poses(model: RobotModel, count: int, seed: int = 0) -> np.ndarray:
    from impactid.model.files import joint_limits

    lower, upper = joint_limits(model)
    return lower + (upper - lower) * np.random.default_rng(seed).random((count, model.n_joints))


# ------------------------------------------------------------------------------------- calibrate
def calibrate(
    logs: Sequence[Log],
    nominal: RobotModel,
    window_s: float = DEFAULT_WINDOW_S,
    friction: bool = True,
    fit: str = "auto",
    offsets: str = "per-log",
    load: bool = False,
    torque_delay_s: float = 0.0,
    torque_bandwidth_hz: float = 0.0,
    armature: bool | None = None,
    uncertainty: NominalUncertainty | None = None,
    forms: Sequence[str] = fr.FORMS,
    folds: int = FOLDS,
    quadrature: str = "auto",
) -> CalibrationResult:
    """Identify the model's rigid-body parameters, rotor inertia and joint friction from collision-free logs.

    Parameters
    ----------
    logs : sequence of Log
        Collision-free data on uniform clocks (for logs with truth, only the contact-free stretches are used).
    nominal : RobotModel
        The model to calibrate: its structure, the prior's centre, and what the fit cannot give (the planar
        arm's l3, the total mass, gravity, the friction smoothing).
    window_s : float
        Length of the averaging windows, s.
    friction : bool
        Identify the joint friction too.
    fit : {"auto", "all", "friction"}
        ``"all"``: every rigid-body parameter (with the prior), the reflected rotor inertia (URDF robots) and
        viscous-Coulomb friction.  ``"auto"``: the same, each joint's friction form chosen by held-out error
        among ``forms`` (with or without a position-dependent offset).  ``"friction"``: viscous-Coulomb friction
        only, on the nominal rigid-body model.  Nothing the prior can carry is refused: the result says what
        the data determined.
    offsets : {"per-log", "common", "none"}
        Constant torque offsets per joint (a torque sensor's bias, a drive's asymmetry).  ``"per-log"``: one
        per log and joint, fitted with the rest so that they do not bias the parameters, but not kept in the
        model (a joint-torque sensor's bias changes from run to run); reported as ``bias{j}@log{k}``.
        ``"common"``: one per joint shared by every log, kept in the model's friction (Gautier's offset
        term).  ``"none"``: no offsets.
    load : bool
        Fit a load-dependent friction per joint (a fraction of |tau_m|, bounded by :data:`MAX_LOAD`).
    torque_delay_s, torque_bandwidth_hz : float
        The drive's logging delay and first-order current filter, undone on tau_m before the fit.
    armature : bool or None
        Fit a reflected rotor inertia per joint (default: whenever the model can carry one and ``fit`` is
        not ``"friction"``).
    uncertainty : NominalUncertainty or None
        The prior (default :class:`NominalUncertainty`).
    forms : sequence of str
        ``fit="auto"``: the friction forms to choose from (:data:`impactid.calibration.friction.FORMS`).
    folds : int
        ``fit="auto"``: contiguous folds for the held-out choice.
    quadrature : {"auto", "left", "midpoint"}
        Where each increment's velocity-dependent terms and torque are taken.  ``"left"``: at its first sample,
        exact when the log samples every control tick of a zero-order-hold torque integrated semi-implicitly (the
        simulated plant; a robot logged at its control rate).  ``"midpoint"``: at the mean of its two samples,
        second-order accurate when a log step spans many control ticks (a 100 Hz log of a 1 kHz controller: on
        the realistic UR10 plant the left rule biases the viscous coefficients by 3 %, the midpoint rule does not).
        ``"auto"``: left at steps up to :data:`LEFT_QUADRATURE_MAX_DT`, midpoint above.

    Raises
    ------
    CalibrationError
        Unusable data: too few collision-free windows, joints that do not move at all, bad options.

    Notes
    -----
    The solves run with one BLAS thread: small dense factorizations on a busy machine are an order of
    magnitude slower with more (measured here: 1.0 s against 0.07 s for one SVD of the fit's Jacobian).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _calibrate(logs, nominal, window_s, friction, fit, offsets, load, torque_delay_s, torque_bandwidth_hz,
                          armature, uncertainty, forms, folds, quadrature)


def _calibrate(logs: Sequence[Log], nominal: RobotModel, window_s: float, friction: bool, fit: str, offsets: str,
               load: bool, torque_delay_s: float, torque_bandwidth_hz: float, armature: bool | None,
               uncertainty: NominalUncertainty | None, forms: Sequence[str], folds: int,
               quadrature: str) -> CalibrationResult:
    t_start = time.perf_counter()
    if quadrature not in QUADRATURES:
        raise CalibrationError(f"quadrature must be one of {', '.join(QUADRATURES)}, got {quadrature!r}")
    if not logs:
        raise CalibrationError("no logs to calibrate from")
    if fit not in FIT_MODES:
        raise CalibrationError(f"fit must be one of {', '.join(FIT_MODES)}, got {fit!r}")
    if offsets not in OFFSET_MODES:
        raise CalibrationError(f"offsets must be one of {', '.join(OFFSET_MODES)}, got {offsets!r}")
    unknown = sorted(set(forms) - set(fr.FORMS))
    if unknown or not forms:
        raise CalibrationError(f"friction forms must be among {', '.join(fr.FORMS)}, got {list(forms)!r}")
    if not (isinstance(folds, int) and 2 <= folds <= 10):
        raise CalibrationError(f"folds must be 2..10, got {folds!r}")
    for name, value, top in (("torque_delay_s", torque_delay_s, 0.1), ("torque_bandwidth_hz", torque_bandwidth_hz, 1e6)):
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and 0 <= value <= top):
            raise CalibrationError(f"{name} must be a number in 0..{top:g}, got {value!r}")
    if not (isinstance(window_s, (int, float)) and np.isfinite(window_s) and window_s > 0):
        raise CalibrationError(f"the window must be a positive number of seconds, got {window_s!r}")
    if fit != "friction" and not friction and fit == "auto":
        fit = "all"
    if fit == "friction" and not friction:
        raise CalibrationError("--fit friction fits the friction: it cannot be combined with --no-friction")
    uncertainty = uncertainty or NominalUncertainty()
    n = nominal.n_joints
    for log in logs:
        if log.n_joints != n:
            raise CalibrationError(f"a log has {log.n_joints} joints, the model ({nominal.robot}) has {n}")
        if not log.uniform:
            raise CalibrationError("a log's clock jitters; resample it first (Log.resampled())")
    rigid = fit != "friction"
    use_armature = (nominal.supports_armature and rigid) if armature is None else bool(armature)
    if use_armature and not nominal.supports_armature:
        raise CalibrationError(f"{nominal.robot}: this model cannot carry a reflected rotor inertia")
    common, per_log = offsets == "common", offsets == "per-log"
    load = bool(load) and friction
    smoothing = nominal.friction.smoothing
    if torque_delay_s or torque_bandwidth_hz:
        logs = [dataclasses.replace(log, tau_m=unfiltered(advanced(log.tau_m, torque_delay_s, log.dt), torque_bandwidth_hz, log.dt))
                for log in logs]
    blocks: list[_Block] = []
    for k, log in enumerate(logs):
        window = int(round(window_s / log.dt))
        if window < 1:
            raise CalibrationError(f"window {window_s!r} s is shorter than the sample period {log.dt!r} s")
        if window >= log.n_samples:
            raise CalibrationError(f"window {window_s!r} s is as long as a whole log ({log.n_samples * log.dt:g} s)")
        midpoint = quadrature == "midpoint" or (quadrature == "auto" and log.dt > LEFT_QUADRATURE_MAX_DT)
        block = _block(log, nominal, window, smoothing, k, midpoint)
        if block is not None:
            blocks.append(block)
    n_windows = sum(b.tau.shape[0] for b in blocks)
    if n_windows < MIN_WINDOWS:
        raise CalibrationError(
            f"too little collision-free data: {n_windows} windows of {window_s:g} s, at least {MIN_WINDOWS} are "
            "needed (record a longer motion, e.g. 10 s of 'impactid excite')")
    speed = np.concatenate([np.stack([np.abs(f.v).max(axis=1) for f in b.features], axis=1) for b in blocks])
    moving = speed.max(axis=0) > MIN_SPEED
    if not moving.any():
        raise CalibrationError("the motion does not excite the dynamics at all (no joint moves; the joints must move)")
    taus = np.concatenate([b.tau for b in blocks])
    torque_scale = np.maximum(uncertainty.friction_share * np.percentile(np.abs(taus), 99, axis=0), uncertainty.friction_floor)
    speed_scale = np.maximum(np.percentile(speed, 90, axis=0), 0.1)
    base = base_parameters(nominal, armature=use_armature) if rigid else None

    def problem(joint_forms: Sequence[fr.JointForm | None], fixed: list[np.ndarray] | None = None) -> _Problem:
        held = fixed is not None
        return _Problem(blocks, nominal, rigid=rigid and not held, armature=use_armature and not held, forms=joint_forms,
                        load=load, common=common, per_log=per_log, n_logs=len(logs), uncertainty=uncertainty,
                        torque_scale=torque_scale, speed_scale=speed_scale, moving=moving, fixed=fixed)

    plain = [fr.JointForm("coulomb") if friction else None for _ in range(n)]
    prob = problem(plain)
    x, rms = _weighted_fit(prob, prob.x0)
    selection: dict[str, Any] = {}
    chosen = plain
    if fit == "auto" and friction:
        chosen, selection, x = _choose_forms(problem, prob, x, forms, folds, window_s)
        prob = problem(chosen)
        x, rms = _weighted_fit(prob, x, _sigma_of(selection))
    notes: list[str] = []
    rejected: list[str] = []
    if load:
        at_bound = [int(j) for j, v in zip(prob.load_joints, x[prob.load]) if v >= LOAD_AT_BOUND * MAX_LOAD]
        if at_bound:
            notes.append(f"load-dependent friction of joint(s) {', '.join(str(j + 1) for j in at_bound)} left out: "
                         f"it reached its bound {MAX_LOAD:g}, absorbing rigid-body model error (it scales with |tau_m| as "
                         "gravity does), not friction")
            keep = np.ones(n, dtype=bool)
            keep[at_bound] = False
            load = keep if keep.any() else False
            previous, prob = prob, problem(chosen)
            x, rms = _weighted_fit(prob, _transfer(previous, x, prob), previous.sigma)
            rejected = [f"fl{j + 1}" for j in at_bound]
    values, cov, mean, std, names = prob.posterior(x)
    post_std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    model = _model_of(prob, x, nominal, chosen, smoothing)
    try:
        from impactid.model.files import check_physical

        check_physical(model)
    except ValueError as exc:  # the parametrization makes this unreachable; say so if it is not
        raise CalibrationError(f"the fit gives a model that is not physically consistent ({exc})") from None
    total_mass = None
    if model.planar and all(log.base_wrench is not None for log in logs):
        total_mass = _total_mass(logs, model)
        model = dataclasses.replace(model, total_mass=total_mass)  # type: ignore[type-var]
    # base parameters: what the data determined
    # base parameters (rigid body and rotor inertia): what the data determined
    if rigid:
        n_rb = len(prob.rb_names)
        ext = np.concatenate([np.arange(prob.rb.start, prob.rb.stop), np.arange(prob.arm.start, prob.arm.stop)])
        n_arm = prob.arm.stop - prob.arm.start
        if prob.planar:  # its nine lumped parameters, linearized from its coordinates
            lift = scipy.linalg.block_diag(prob.phi_jacobian(x), np.eye(n_arm))
            ext_values = np.concatenate([prob.phi(x), values[prob.arm]])
        else:
            lift = np.eye(ext.size)
            ext_values = values[ext]
        mat = base.matrix @ lift
        base_names, base_values = base.names, base.matrix @ ext_values
        base_std = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", mat, cov[np.ix_(ext, ext)], mat), 0.0))
        base_prior = np.sqrt(np.einsum("ij,j,ij->i", mat, std[ext] ** 2, mat))
        regressor = np.concatenate([p["a"] for p in prob.parts]).reshape(-1, n_rb)
        if n_arm:
            qdd = np.concatenate([p["qdd"] for p in prob.parts])
            regressor = np.concatenate([regressor, (qdd[:, :, None] * np.eye(n)).reshape(-1, n)], axis=1)
        a_base = regressor[:, base.independent]
    else:
        base_names, base_values, base_std, base_prior = (), None, None, None
        a_base = np.zeros((prob.n_rows * n, 0))
    condition = _condition(prob, x, a_base)
    weak_names = tuple(f"joint{j + 1}" for j in range(n) if not moving[j])
    with np.errstate(invalid="ignore", divide="ignore"):
        undetermined = [nm for nm, s, p in zip(names, post_std, std) if np.isfinite(p) and s > DETERMINED_RATIO * p]
    undetermined += rejected
    resid = prob.data_residual(x)
    fit_time = time.perf_counter() - t_start
    return CalibrationResult(
        model=model, names=tuple(names), values=values, std_errors=post_std,
        fit_rms_nm=float(np.sqrt(np.mean(resid**2))), condition_number=condition, n_windows=n_windows,
        n_samples=sum(b.samples for b in blocks), total_mass_kg=total_mass, nominal_values=mean,
        kept_nominal=tuple(undetermined), fit=fit, prior_std=std, joint_rms_nm=np.sqrt(np.mean(resid**2, axis=0)),
        joint_sigma_nm=prob.sigma.copy(), base_names=tuple(base_names), base_values=base_values, base_std=base_std,
        base_prior_std=base_prior,
        friction_forms=tuple("none" if f is None else f.label() for f in chosen), selection=selection,
        weak=weak_names, fit_time_s=fit_time, uncertainty=uncertainty, notes=tuple(notes),
    )


def _weighted_fit(prob: _Problem, x0: np.ndarray, sigma: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The per-joint weighting loop: start from ``sigma`` (default: each joint's rms residual at ``x0``), fit,
    re-measure each joint's level (inflated for correlation), refit, until the levels settle (within
    :data:`REWEIGHT_TOLERANCE`) or :data:`REWEIGHTINGS` fits."""
    prob.sigma = np.asarray(sigma, dtype=float) if sigma is not None else prob.reweight(x0, 0.0)[0]
    x = x0
    rms = prob.sigma
    for _ in range(REWEIGHTINGS):
        x = prob.solve(x)
        rms, level = prob.reweight(x, float(len(x)))
        settled = np.max(np.abs(level / prob.sigma - 1.0)) < REWEIGHT_TOLERANCE
        prob.sigma = level
        if settled:
            break
    return x, rms


def _sigma_of(selection: dict[str, Any]) -> np.ndarray:
    return np.asarray(selection.pop("_sigma"), dtype=float)


def _grouped(prob: _Problem, r: np.ndarray, group: int) -> np.ndarray:
    """Window residuals (rows, n) of ``prob``'s selected windows averaged over runs of ``group`` consecutive
    windows of each block (a trailing incomplete run dropped)."""
    out, start = [], 0
    for part in prob.parts:
        w = part["tau"].shape[0]
        chunk = r[start:start + w]
        start += w
        m = (w // group) * group
        if m:
            out.append(chunk[:m].reshape(-1, group, r.shape[1]).mean(axis=1))
    return np.concatenate(out) if out else np.zeros((0, r.shape[1]))


def _choose_forms(problem: Any, prob: _Problem, x: np.ndarray, forms: Sequence[str], folds: int, window_s: float
                  ) -> tuple[list[fr.JointForm], dict[str, Any], np.ndarray]:
    """Each joint's friction form by held-out error.

    Each block's windows are cut into ``folds`` contiguous stretches.  For each fold, the rigid body and
    rotor inertia are fitted (with viscous-Coulomb friction) on the other folds only; then every candidate
    friction form is fitted on those folds with that rigid body held, and scored on the fold neither saw.
    The held-out error is scored on the window residuals averaged over :data:`FLOOR_WINDOW_S` (white sensor
    noise averages out, a friction form's error does not).  A joint keeps the simplest form unless a richer one
    lowers its held-out error significantly (by more than :data:`SELECTION_Z` standard errors of the paired
    difference: on the real UR10's 2.8 s the form with merely the lowest error, a sigmoid on joint 2, doubles
    the floor on the data after it); then, the same way and on every fold too, a position-dependent offset
    (a function of the angle can extrapolate badly to angles the fit did not see).
    """
    n = prob.n
    sigma = prob.sigma.copy()
    splits = [np.minimum((folds * np.arange(b.tau.shape[0])) // max(b.tau.shape[0], 1), folds - 1) for b in prob.blocks]
    held = []
    for k in range(folds):
        train = [np.flatnonzero(sp != k) for sp in splits]
        test = [np.flatnonzero(sp == k) for sp in splits]
        prob.select(train)
        xk = prob.solve(x, max_nfev=40)
        prob.select(None)
        held.append(([prob.known(xk, part) for part in prob.parts], train, test, xk))

    def held_out(joint_forms: list[fr.JointForm]) -> tuple[np.ndarray, np.ndarray]:
        """Held-out squared window residuals (all folds' held-out windows, n) and the fold of each."""
        errors, fold = [], []
        for k, (fixed, train, test, xk) in enumerate(held):
            cand = problem(joint_forms, fixed=fixed)
            cand.sigma = sigma
            start = _transfer(prob, xk, cand)
            cand.select(train)
            xs = cand.solve(start, max_nfev=100)
            cand.select(test)
            r = _grouped(cand, cand.data_residual(xs), group)
            errors.append(r**2)
            fold.append(np.full(r.shape[0], k))
        cand.select(None)
        return np.concatenate(errors), np.concatenate(fold)

    group = max(1, int(round(FLOOR_WINDOW_S / window_s)))

    def better(richer: np.ndarray, simpler: np.ndarray, fold: np.ndarray, every_fold: bool) -> np.ndarray:
        """Per joint: the richer form lowers the held-out squared error significantly (the paired difference's
        mean above SELECTION_Z of its standard error, the windows' lag-one correlation counted), and with
        ``every_fold`` on every fold too."""
        diff = simpler - richer
        m = diff.shape[0]
        mean = diff.mean(axis=0)
        centred = diff - mean
        rho = np.clip(np.sum(centred[1:] * centred[:-1], axis=0) / np.maximum(np.sum(centred**2, axis=0), 1e-300), 0, 0.9)
        se = centred.std(axis=0) * np.sqrt((1 + rho) / (1 - rho) / max(m, 1))
        ok = mean > SELECTION_Z * np.maximum(se, 1e-300)
        if every_fold:
            ok &= np.all([diff[fold == k].mean(axis=0) > 0 for k in range(folds)], axis=0)
        return ok

    def rms(errors: np.ndarray, fold: np.ndarray) -> list[list[float]]:
        return [np.sqrt(errors[fold == k].mean(axis=0)).tolist() for k in range(folds)]

    simplest = "coulomb" if "coulomb" in forms else forms[0]
    errors = {form: held_out([fr.JointForm(form) for _ in range(n)]) for form in forms}
    fold = errors[simplest][1]
    best = []
    current = np.empty_like(errors[simplest][0])
    for j in range(n):
        pick = simplest
        for form in forms:  # a richer form that beats the current pick significantly
            if form != pick and better(errors[form][0][:, j:j + 1], errors[pick][0][:, j:j + 1], fold, False)[0]:
                pick = form
        best.append(pick)
        current[:, j] = errors[pick][0][:, j]
    with_position = held_out([fr.JointForm(f, position=True) for f in best])
    use = better(with_position[0], current, fold, True)  # a function of q can extrapolate badly: every fold too
    chosen = [fr.JointForm(f, position=bool(use[j])) for j, f in enumerate(best)]
    table = {form: rms(*errors[form]) for form in forms}
    table["chosen+position"] = rms(*with_position)
    selection = {"held_out_rms_nm": table, "folds": folds, "chosen": [c.label() for c in chosen],
                 "rule": f"a richer form must lower the held-out squared error of {FLOOR_WINDOW_S:g} s means by more than "
                 f"{SELECTION_Z:g} standard errors of the paired difference (a position-dependent offset: on every fold "
                 "too)",
                 "_sigma": sigma.tolist()}
    return chosen, selection, _transfer(prob, x, problem(chosen))


def _transfer(src: _Problem, x: np.ndarray, dst: _Problem) -> np.ndarray:
    """A starting point for ``dst`` from the solution ``x`` of ``src``: shared quantities carried over, the
    friction of each joint started from the viscous-Coulomb values of ``src``."""
    out = dst.x0.copy()
    index = {name: i for i, name in enumerate(src.names)}
    for i, name in enumerate(dst.names):
        if name in index:
            out[i] = x[index[name]]
    for j, form in enumerate(dst.forms):
        if form is None or src.forms[j] is None:
            continue
        if src.forms[j] != form:
            s = dict(zip(src.forms[j].kinds(), x[src.fric[j]]))
            out[dst.fric[j]] = fr.start(form, s.get("fv", 0.0), s.get("fc", 0.5 * s.get("phi1", 0.0)))
    return np.clip(out, dst.lower, dst.upper)


def _model_of(prob: _Problem, x: np.ndarray, nominal: RobotModel, forms: Sequence[fr.JointForm | None],
              smoothing: float) -> RobotModel:
    """The calibrated model at the solution ``x``."""
    n = nominal.n_joints
    phi = prob.phi(x)
    try:
        model = nominal.with_parameters(phi, source="calibrated") if prob.rigid else \
            nominal.with_parameters(nominal.parameters(), source="calibrated")
    except ValueError as exc:
        raise CalibrationError(f"the fit gives non-physical parameters ({exc})") from None
    if prob.arm.stop > prob.arm.start:
        model = model.with_armature(x[prob.arm])
    fv, fc, fs, vs = np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 0.05)
    sig = np.zeros((3, n))
    sig[1] = 1.0
    pos = np.zeros((2, n))
    for j, form in enumerate(forms):
        if form is None:
            continue
        vals = dict(zip(form.kinds(), x[prob.fric[j]]))
        fv[j] = vals.get("fv", 0.0)
        fc[j] = vals.get("fc", 0.0)
        fs[j] = vals.get("fs", 0.0)
        vs[j] = vals.get("vs", 0.05)
        if form.form == "sigmoid":
            sig[:, j] = vals["phi1"], vals["phi2"], vals["phi3"]
        if form.position:
            pos[:, j] = vals["pa"], vals["pb"]
    load = np.zeros(n)
    load[prob.load_joints] = x[prob.load]
    load = tuple(float(v) for v in load) if prob.load.stop > prob.load.start else ()
    offset = tuple(float(v) for v in x[prob.off]) if prob.off.stop > prob.off.start else ()
    friction = JointFriction(viscous=tuple(np.maximum(fv, 0.0)), coulomb=tuple(np.maximum(fc, 0.0)), smoothing=smoothing,
                             offset=offset, load=tuple(min(max(v, 0.0), 0.5) for v in load),
                             stribeck=tuple(np.maximum(fs, 0.0)), stribeck_velocity=tuple(vs),
                             sigmoid=tuple(map(tuple, sig)) if sig[0].any() else (),
                             position=tuple(map(tuple, pos)) if pos.any() else ())
    return model.with_friction(friction)


def _condition(prob: _Problem, x: np.ndarray, a_base: np.ndarray) -> float:
    """Condition number of the weighted base regressor with the other fitted columns (unit-norm columns)."""
    data = prob._data_jacobian(x, phi_space=True)
    others = np.ones(len(prob.names), dtype=bool)
    others[prob.rb] = False
    others[prob.arm] = False
    others[prob.bias] = False
    mat = np.concatenate([a_base, data[:, others]], axis=1) / np.tile(prob.sigma, prob.n_rows)[:, None]
    norms = np.linalg.norm(mat, axis=0)
    mat = mat[:, norms > 0] / norms[norms > 0]
    if mat.shape[1] == 0:
        return float("inf")
    s = np.linalg.svd(mat, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def _total_mass(logs: Sequence[Log], model: RobotModel) -> float:
    """Least-squares m from the vertical linear-momentum balance, with semi-implicit increments:
    J_P[k-1] (q_dot[k] - q_dot[k-1]) + dt (dJ_P/dt q_dot)[k-1] + dt W_F[k-1] = -dt m g (z component)."""
    lhs, span = 0.0, 0.0
    for log in logs:
        force = log.base_force()
        assert force is not None
        q, qd = log.q[:-1], log.qd[:-1]
        inc = np.einsum("nij,nj->ni", model.linear_momentum_jacobian(q), np.diff(log.qd, axis=0))
        inc += log.dt * (model.linear_momentum_bias(q, qd) + force[:-1])
        usable = _usable(log)
        lhs += float(inc[usable, 2].sum())
        span += float(usable.sum()) * log.dt
    return float(-lhs / (span * model.gravity))


def free_motion_floor(model: RobotModel, log: Log, window_s: float = FLOOR_WINDOW_S, remove_bias: bool = False) -> np.ndarray:
    """RMS per joint of the model's torque error on collision-free motion, averaged over windows, N m.

    The momentum increments of ``log`` under ``model`` (one inverse-dynamics call per sample, with the
    model's friction) minus the motor torque, summed over windows and divided by their length: white
    sensor noise averages out, model error and unmodelled friction do not.  ``remove_bias`` subtracts each
    joint's mean over the log first (the run's constant torque-sensor bias, which no model can know).
    """
    window = int(round(window_s / log.dt))
    usable = _usable(log)
    n_win = usable.size // window
    if n_win == 0:
        return np.zeros(log.n_joints)
    cut = n_win * window
    dt = log.dt
    qdd = (log.qd[1:cut + 1] - log.qd[:cut]) / dt
    tau = model.friction.transmitted(log.tau_m[:cut], log.qd[:cut])
    inc = dt * (model.inverse_dynamics(log.q[:cut], log.qd[:cut], qdd) - tau)
    ok = usable[:cut].reshape(n_win, window).all(axis=1)
    resid = inc.reshape(n_win, window, -1).sum(axis=1)[ok] / window_s
    if resid.shape[0] == 0:
        return np.zeros(log.n_joints)
    if remove_bias:
        resid = resid - resid.mean(axis=0)
    return np.sqrt(np.mean(resid**2, axis=0))
