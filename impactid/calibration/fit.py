"""Self-calibration: the dynamic parameters identified from collision-free motion, on any robot.

The dynamics are linear in the rigid-body parameters (the planar arm's nine lumped parameters, or
Pinocchio's ten standard parameters per link) and in joint friction (viscous, Coulomb and a constant offset,
sign-smoothed by a tanh), so they follow from least squares on collision-free data.  Noisy sensors and
no measured acceleration call for a formulation without double differentiation: the momentum
increments of one semi-implicit step,

    dt Y(q[k-1], q_dot[k-1], (q_dot[k] - q_dot[k-1]) / dt) phi = dt tau_m[k-1],

summed over short windows (only first differences of the velocity appear, and the sum telescopes, so
the velocity noise does not grow with the window).  On an ideal log of the semi-implicit plant the
increments are exact, and so is the fit.

**Base parameters.**  Joint torques do not determine every standard parameter (a link's mass never
shows alone).  The regressor at random states is reduced by a QR factorization with column pivoting
(Gautier's numerical method): the first r pivoted columns are independent, the others combine them,
Y_D = Y_I K, so the r base parameters beta = phi_I + K phi_D are what the data can give (the base
regressor is Y_I).  The calibrated model keeps the nominal values in the dependent columns and puts
beta - K phi_D in the independent ones: the same torques, inertia matrix and gravity for every state as
beta implies, though not necessarily a physical set of link inertias.  The
planar arm's nine lumped parameters are already base parameters (rank 9).

Joint torques cannot separate masses from lengths, but the planar arm's lumped parameters contain the
link lengths that Eq. (9) needs (b12 / g2 = b13 / g3 = l1, b23 / g3 = l2); the calibrated planar model
takes l1 and l2 from the fit.  The planar arm's total mass, which the base-wrench pipeline needs, is
identified too when every log carries a base force sensor.

Whatever the data cannot determine (a condition number above :data:`MAX_CONDITION`, or a standard
error above its bound) is refused, naming the parameters.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg

from impactid.io.log import Log
from impactid.model.base import JointFriction, RobotModel
from impactid.util.signals import advanced, unfiltered

DEFAULT_WINDOW_S = 0.05
"""Summing window of the fit, s."""
FLOOR_WINDOW_S = 0.2
"""Window of :func:`free_motion_floor`, s: long enough that white sensor noise averages out (its share is
~0.02 N m here on the realistic preset), leaving the model's systematic error."""
MAX_CONDITION = 1e4
"""Largest condition number (columns scaled to unit norm) accepted for the stacked regressor."""
MAX_RELATIVE_ERROR = 0.02
"""Largest standard error of a base parameter, relative to its nominal value, before it counts as poorly
excited (plus an absolute floor by the parameter's kind, see :data:`ERROR_FLOORS`)."""
MAX_FRICTION_ERROR = 0.05
"""Largest standard error of a friction coefficient before it counts as poorly excited, N m (s/rad)."""
MAX_LOAD_ERROR = 0.002
"""The same for a load-dependent friction coefficient (a fraction of the transmitted torque)."""
MAX_LOAD = 0.1
"""Largest plausible load-dependent friction coefficient (a gear losing 10 % of its torque to the load
term); a larger fitted value is the term soaking up rigid-body model error (it scales with |tau_m|, as
gravity does), not friction: it counts as not determined."""
FRICTION_RELATIVE_ERROR = 0.3
"""With ``fit="auto"`` or ``"friction"``: a friction coefficient whose standard error exceeds this fraction
of its value (and :data:`MAX_FRICTION_ERROR`) is not determined by the data; it is left at zero and named."""
ERROR_FLOORS = {"m": 0.01, "mc": 0.002, "I": 0.001}
"""Absolute floors of the standard-error bound of a URDF robot's base parameters by the kind of their
leading standard parameter: mass (kg), first moment (kg m), inertia (kg m^2)."""
RANK_TOLERANCE = 1e-8
"""Relative tolerance of the rank decision in the base-parameter QR."""
CHUNK_WINDOWS = 512
"""Windows per chunk of the regressor (memory stays bounded on long logs)."""


FIT_MODES = ("all", "auto", "friction")
OFFSET_MODES = ("per-log", "common", "none")
"""What :func:`calibrate` fits (see its ``fit`` parameter)."""


class CalibrationError(ValueError):
    """The data cannot determine the parameters (one-line message saying which and why)."""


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

    def reduce(self, phi: np.ndarray) -> np.ndarray:
        """beta from a full parameter vector phi (p,)."""
        return phi[self.independent] + self.combination @ phi[self.dependent]

    def expand(self, beta: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """A full parameter vector whose base parameters are ``beta``: the dependent columns keep the
        ``reference`` values (p,) (so every link keeps a mass, which Pinocchio's inertias need) and the
        independent ones take ``beta - K phi_D``."""
        out = np.array(reference, dtype=float)
        out[self.independent] = beta - self.combination @ out[self.dependent]
        return out


def base_parameters(model: RobotModel, samples: int = 60, seed: int = 0) -> BaseParameters:
    """Base parameters of ``model`` from its regressor at seeded random states (QR with column pivoting)."""
    rng = np.random.default_rng(seed)
    n = model.n_joints
    q = rng.uniform(-np.pi, np.pi, (samples, n))
    qd = rng.uniform(-2.0, 2.0, (samples, n))
    qdd = rng.uniform(-5.0, 5.0, (samples, n))
    y = model.regressor(q, qd, qdd).reshape(samples * n, -1)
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
    names = model.parameter_names
    labels = tuple(names[i] + ("+..." if combination[j].any() else "") for j, i in enumerate(independent))
    return BaseParameters(independent=independent, dependent=dependent, combination=combination, names=labels)


@dataclass(frozen=True)
class CalibrationResult:
    """An identified model and how well the data determined it.

    Attributes
    ----------
    model : RobotModel
        The calibrated model (``source="calibrated"``).
    names : tuple of str
        Parameter names (base parameters, then friction), in the order of ``values`` and ``std_errors``.
    values, std_errors : numpy.ndarray, shape (p,)
        Estimates and their standard errors (from the fit residual).
    fit_rms_nm : float
        RMS of the fit residual, as a mean torque over each window, N m.
    condition_number : float
        Of the stacked regressor with columns scaled to unit norm.
    n_windows, n_samples : int
        Windows (each gives one equation per joint) and samples used.
    total_mass_kg : float or None
        The identified total mass, when the logs had a base sensor (planar arm; else the nominal one is kept).
    nominal_values : numpy.ndarray, shape (p,)
        The same parameters of the nominal model (friction: zero).
    kept_nominal : tuple of str
        Base parameters the data could not determine, kept at their nominal values (``fit`` auto or friction;
        their ``std_errors`` are NaN).
    fit : str
        The ``fit`` mode used.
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

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly report (the ``calibration`` block of model.json)."""
        return {
            "parameters": dict(zip(self.names, map(float, self.values))),
            "std_errors": {k: (None if not np.isfinite(v) else float(v)) for k, v in zip(self.names, self.std_errors)},
            "fit": self.fit,
            "kept_nominal": list(self.kept_nominal),
            "fit_rms_nm": self.fit_rms_nm,
            "condition_number": self.condition_number,
            "n_windows": self.n_windows,
            "n_samples": self.n_samples,
            "total_mass_kg": self.total_mass_kg,
        }


def _friction_columns(qd: np.ndarray, smoothing: float, offsets: bool, tau: np.ndarray | None = None) -> np.ndarray:
    """Friction regressor (..., n, k n): viscous, Coulomb, then offset, then (with ``tau``, the measured
    torque) the load-dependent term |tau| tanh(q_dot / smoothing), one column per joint each."""
    n = qd.shape[-1]
    eye = np.eye(n)
    sign = np.tanh(qd / smoothing)
    parts = [qd[..., :, None] * eye, sign[..., :, None] * eye]
    if offsets:
        parts.append(np.broadcast_to(eye, qd.shape[:-1] + (n, n)))
    if tau is not None:
        parts.append((np.abs(tau) * sign)[..., :, None] * eye)
    return np.concatenate(parts, axis=-1)


def _usable(log: Log) -> np.ndarray:
    """Increments k = 1..N-1 whose both samples are contact-free (all, for a log without truth)."""
    if log.has_truth:
        free = log.contact_link == 0
        return free[:-1] & free[1:]
    return np.ones(log.n_samples - 1, dtype=bool)


def _windows(log: Log, model: RobotModel, base: BaseParameters | None, window: int, friction: bool,
             smoothing: float, offsets: bool = False, load: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Stacked window sums (rows (W, n, p), targets (W, n)) of one log's collision-free stretches."""
    n = log.n_joints
    usable = _usable(log)
    n_win = usable.size // window
    width = (len(base.independent) if base is not None else len(model.parameter_names)) + \
        ((2 + int(offsets) + int(load)) * n if friction else 0)
    if n_win == 0:
        return np.zeros((0, n, width)), np.zeros((0, n))
    ok = usable[:n_win * window].reshape(n_win, window).all(axis=1)
    rows_out, target_out = [], []
    dt = log.dt
    for w0 in range(0, n_win, CHUNK_WINDOWS):
        w1 = min(w0 + CHUNK_WINDOWS, n_win)
        keep = ok[w0:w1]
        if not keep.any():
            continue
        a, b = w0 * window, w1 * window  # increments a..b-1 use samples a..b
        q0, qd0 = log.q[a:b], log.qd[a:b]
        qdd = (log.qd[a + 1:b + 1] - qd0) / dt
        y = model.regressor(q0, qd0, qdd)
        if base is not None:
            y = y[..., base.independent]  # Y phi = Y_I (phi_I + K phi_D) = Y_I beta
        if friction:
            y = np.concatenate([y, _friction_columns(qd0, smoothing, offsets, log.tau_m[a:b] if load else None)], axis=-1)
        y = dt * y
        target = dt * log.tau_m[a:b]
        count = w1 - w0
        rows_out.append(y.reshape(count, window, n, -1).sum(axis=1)[keep])
        target_out.append(target.reshape(count, window, n).sum(axis=1)[keep])
    if not rows_out:
        return np.zeros((0, n, width)), np.zeros((0, n))
    return np.concatenate(rows_out), np.concatenate(target_out)


def _richer_data_advice(logs: Sequence[Log]) -> str:
    """What to record for a fit the data cannot determine: an excitation run, or, when the logs already are
    excitation runs, more of them (other seeds) or longer ones (no advice to record what was given)."""
    excited = sum(1 for log in logs if isinstance(log.meta.get("scenario"), dict)
                  and log.meta["scenario"].get("name") == "excitation")
    seconds = sum(float(log.t[-1] - log.t[0]) for log in logs)
    if excited == len(logs):
        return (f"the {'log is an excitation run' if excited == 1 else f'{excited} logs are excitation runs'} "
                f"({seconds:.3g} s): calibrate from several of them together (other --seed values) or longer ones")
    return ("record a longer or richer collision-free motion (e.g. 'impactid simulate --scenario excitation', "
            "10 s or more)")


def _error_limits(model: RobotModel, base: BaseParameters | None, nominal: np.ndarray, friction_floors: np.ndarray) -> np.ndarray:
    limits = MAX_RELATIVE_ERROR * np.abs(nominal)
    if base is not None and not model.planar:
        names = model.parameter_names
        for j, i in enumerate(base.independent):
            leading = names[i].split("_")[0]
            kind = "m" if leading == "m" else "mc" if leading.startswith("mc") else "I"
            limits[j] += ERROR_FLOORS[kind]
    return np.concatenate([limits, friction_floors])


def calibrate(
    logs: Sequence[Log],
    nominal: RobotModel,
    window_s: float = DEFAULT_WINDOW_S,
    friction: bool = True,
    fit: str = "all",
    offsets: str = "per-log",
    load: bool = False,
    torque_delay_s: float = 0.0,
    torque_bandwidth_hz: float = 0.0,
) -> CalibrationResult:
    """Identify the model's base parameters (and joint friction) from collision-free logs.

    Parameters
    ----------
    logs : sequence of Log
        Collision-free data (for logs with truth, only the contact-free stretches are used).
    nominal : RobotModel
        The model to calibrate: its structure, and what the fit cannot give (the planar arm's l3, the
        total mass, gravity, the friction smoothing).
    window_s : float
        Length of the summing windows, s.
    friction : bool
        Identify the joint friction too (viscous, Coulomb and offset).
    fit : {"all", "auto", "friction"}
        ``"all"``: every base parameter and the friction, refused (naming them) when the data cannot
        determine one.  ``"friction"``: only the friction, on top of the nominal rigid-body model.
        ``"auto"``: the friction and those base parameters the motion determines (added one by one in the
        order of a pivoted QR of the regressor while the condition number and every standard error stay
        within bounds); the others keep their nominal values and are named in ``kept_nominal``.
    offsets : {"per-log", "common", "none"}
        Constant torque offsets per joint (a torque sensor's bias, a drive's asymmetry).  ``"per-log"``: one
        per log and joint, fitted with the rest so that they do not bias the parameters, but not kept in the
        model (a joint-torque sensor's bias changes from run to run); reported as ``sensor_bias``.
        ``"common"``: one per joint shared by every log, kept in the model's friction (Gautier's offset
        term).  ``"none"``: no offsets.  The motion must separate an offset from gravity (a joint whose
        gravity torque hardly changes over the motion cannot tell them apart).

    Raises
    ------
    CalibrationError
        Too little data, or parameters the motion does not excite (named).
    """
    if not logs:
        raise CalibrationError("no logs to calibrate from")
    if fit not in FIT_MODES:
        raise CalibrationError(f"fit must be one of {', '.join(FIT_MODES)}, got {fit!r}")
    if offsets not in OFFSET_MODES:
        raise CalibrationError(f"offsets must be one of {', '.join(OFFSET_MODES)}, got {offsets!r}")
    common = offsets == "common" and friction
    per_log = offsets == "per-log"
    load = bool(load) and friction
    for name, value, top in (("torque_delay_s", torque_delay_s, 0.1), ("torque_bandwidth_hz", torque_bandwidth_hz, 1e6)):
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and 0 <= value <= top):
            raise CalibrationError(f"{name} must be a number in 0..{top:g}, got {value!r}")
    if not (isinstance(window_s, (int, float)) and np.isfinite(window_s) and window_s > 0):
        raise CalibrationError(f"the window must be a positive number of seconds, got {window_s!r}")
    n = nominal.n_joints
    for log in logs:
        if log.n_joints != n:
            raise CalibrationError(f"a log has {log.n_joints} joints, the model ({nominal.robot}) has {n}")
        if not log.uniform:
            raise CalibrationError("a log's clock jitters; resample it first (Log.resampled())")
    smoothing = nominal.friction.smoothing
    base = None if nominal.planar else base_parameters(nominal)
    rb_names = nominal.parameter_names if base is None else base.names
    kinds = ("fv", "fc") + (("off",) if common else ()) + (("fl",) if load else ())
    friction_names = tuple(f"{kind}{i + 1}" for kind in kinds for i in range(n)) if friction else ()
    friction_floors = np.array([MAX_LOAD_ERROR if name.startswith("fl") else MAX_FRICTION_ERROR for name in friction_names])
    if torque_delay_s or torque_bandwidth_hz:
        logs = [dataclasses.replace(log, tau_m=unfiltered(advanced(log.tau_m, torque_delay_s, log.dt), torque_bandwidth_hz, log.dt))
                for log in logs]
    bias_names = tuple(f"bias{j + 1}@log{k + 1}" for k in range(len(logs)) for j in range(n)) if per_log else ()
    names = tuple(rb_names) + friction_names + bias_names
    parts = []
    n_samples = 0
    for log in logs:
        window = int(round(window_s / log.dt))
        if window < 1:
            raise CalibrationError(f"window {window_s!r} s is shorter than the sample period {log.dt!r} s")
        if window >= log.n_samples:
            raise CalibrationError(f"window {window_s!r} s is as long as a whole log ({log.n_samples * log.dt:g} s)")
        a, b = _windows(log, nominal, base, window, friction, smoothing, common, load)
        if per_log:  # this log's bias enters each window sum as window_s x bias
            bias = np.zeros(a.shape[:2] + (len(bias_names),))
            k = len(parts)
            bias[:, :, k * n:(k + 1) * n] = window * log.dt * np.eye(n)
            a = np.concatenate([a, bias], axis=-1)
        parts.append((a, b))
        n_samples += a.shape[0] * window
    a = np.concatenate([p[0] for p in parts]).reshape(-1, len(names))
    b = np.concatenate([p[1] for p in parts]).reshape(-1)
    n_windows = a.shape[0] // n
    n_fit = len(names) if fit == "all" else len(friction_names)
    if a.shape[0] < 3 * n_fit:
        raise CalibrationError(
            f"too little collision-free data: {n_windows} windows of {window_s:g} s give {a.shape[0]} equations, "
            f"at least {3 * n_fit} are needed for {n_fit} parameters (record a longer motion, e.g. 10 s of "
            "'impactid simulate --scenario excitation')"
        )
    phi_nominal = nominal.parameters()
    rb_nominal = phi_nominal if base is None else base.reduce(phi_nominal)
    limit = np.concatenate([_error_limits(nominal, base, rb_nominal, friction_floors), np.full(len(bias_names), np.inf)])
    n_rb = len(rb_names)
    nuisance = np.arange(n_rb + len(friction_names), len(names))
    if fit == "all":
        chosen = np.arange(len(names))
        fitted = _solve(a, b, names, limit)
        if fitted.problem:
            raise CalibrationError(f"the data cannot determine {fitted.problem}; {_richer_data_advice(logs)}, or fit "
                                   "only what it determines (--fit auto or --fit friction)")
        values, std, condition, resid = fitted.values, fitted.std, fitted.condition, fitted.resid
        loads = [(name, v) for name, v in zip(names, values) if name.startswith("fl") and abs(v) > MAX_LOAD]
        if loads:
            raise CalibrationError(
                f"the load-dependent friction {loads[0][0]} = {loads[0][1]:.3g} is not physical (> {MAX_LOAD:g}): it is "
                "absorbing rigid-body model error; fit without --load-friction, or with --fit auto")
    else:
        if not friction:
            raise CalibrationError(f"--fit {fit} fits the friction: it cannot be combined with --no-friction")
        b = b - a[:, :n_rb] @ rb_nominal  # what the nominal rigid-body model leaves
        friction_cols = _determined_friction(a, b, names, np.arange(n_rb, n_rb + len(friction_names)), nuisance,
                                             friction_floors)
        if friction_cols.size == nuisance.size:
            raise CalibrationError("the data cannot determine any friction coefficient; record a longer "
                                   "collision-free motion in which every joint moves both ways")
        limit[n_rb:] = np.inf  # friction is judged by _determined_friction
        chosen = (_excited_columns(a, b, names, limit, n_rb, friction_cols) if fit == "auto" else friction_cols)
        fitted = _solve(a[:, chosen], b, tuple(names[i] for i in chosen), limit[chosen])
        values = np.concatenate([rb_nominal, np.zeros(len(friction_names) + len(bias_names))])
        values[chosen] += fitted.values
        std = np.full(len(names), np.nan)
        std[chosen] = fitted.std
        condition, resid = fitted.condition, fitted.resid
    kept = tuple(names[i] for i in range(n_rb + len(friction_names)) if i not in set(chosen.tolist())) if fit != "all" else ()
    rb = values[:n_rb]
    phi = rb if base is None else base.expand(rb, phi_nominal)
    try:
        model = nominal.with_parameters(phi, source="calibrated")
    except ValueError as exc:
        raise CalibrationError(f"the fit gives non-physical parameters ({exc})") from None
    if model.planar and min(model.parameters()[:3]) <= 0:  # type: ignore[attr-defined]
        raise CalibrationError("the fit gives non-physical parameters (an inertia a_i not positive)")
    def kind(name: str) -> tuple[float, ...]:
        if name not in kinds or not friction:
            return (0.0,) * n
        start = n_rb + kinds.index(name) * n
        return tuple(float(x) for x in values[start:start + n])

    positive = {k: tuple(max(x, 0.0) for x in kind(k)) for k in ("fv", "fc", "fl")}
    model = model.with_friction(JointFriction(positive["fv"], positive["fc"], smoothing, offset=kind("off"),
                                              load=tuple(min(x, 0.5) for x in positive["fl"])))
    total_mass = None
    if model.planar and all(log.base_wrench is not None for log in logs):
        total_mass = _total_mass(logs, model)
        model = dataclasses.replace(model, total_mass=total_mass)  # type: ignore[type-var]
    return CalibrationResult(
        model=model, names=names, values=values, std_errors=std,
        fit_rms_nm=float(np.sqrt(np.mean(resid**2))) / window_s, condition_number=condition,
        n_windows=n_windows, n_samples=n_samples, total_mass_kg=total_mass,
        nominal_values=np.concatenate([rb_nominal, np.zeros(len(friction_names) + len(bias_names))]),
        kept_nominal=kept, fit=fit,
    )


@dataclass(frozen=True)
class _Fit:
    values: np.ndarray
    std: np.ndarray
    condition: float
    resid: np.ndarray
    problem: str  # empty when every parameter is determined


def _solve(a: np.ndarray, b: np.ndarray, names: Sequence[str], limit: np.ndarray) -> _Fit:
    """Least squares with columns scaled to unit norm, standard errors from the residual, and the verdict."""
    norms = np.linalg.norm(a, axis=0)
    if np.any(norms == 0):
        dead = [name for name, x in zip(names, norms) if x == 0]
        return _Fit(np.zeros(len(names)), np.full(len(names), np.inf), float("inf"), b,
                    f"{', '.join(dead[:6])}: the motion does not excite them at all (the joints must move)")
    scaled = a / norms
    u, s, vt = np.linalg.svd(scaled, full_matrices=False)
    condition = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    values = (vt.T @ ((u.T @ b) / s)) / norms
    resid = b - a @ values
    sigma2 = float(resid @ resid) / max(a.shape[0] - len(names), 1)
    std = np.sqrt(np.maximum(np.diag((vt.T / s**2) @ vt) * sigma2, 0.0)) / norms
    poor = [name for name, e, lim in zip(names, std, limit) if e > lim]
    problem = ""
    if condition > MAX_CONDITION or poor:
        weakest = names[int(np.argmax(np.abs(vt[-1])))]
        which = ", ".join(poor[:6]) + (f" and {len(poor) - 6} more" if len(poor) > 6 else "") if poor else weakest
        problem = f"{which} (condition number {condition:.3g}, limit {MAX_CONDITION:g})"
    return _Fit(values, std, condition, resid, problem)


def _determined_friction(a: np.ndarray, b: np.ndarray, names: Sequence[str], candidates: np.ndarray,
                         always: np.ndarray, floors: np.ndarray) -> np.ndarray:
    """Columns ``always`` plus those of ``candidates`` (friction coefficients) the data determines: fit them
    all, drop the least determined candidate whose standard error exceeds max(its floor, FRICTION_RELATIVE_ERROR
    x |value|) (``floors``: one per candidate, MAX_FRICTION_ERROR or MAX_LOAD_ERROR), refit, repeat."""
    floor_of = {int(i): float(f) for i, f in zip(candidates, floors)}
    cols = [int(i) for i in candidates]
    while cols:
        every = np.concatenate([np.asarray(cols, dtype=int), always]).astype(int)
        fitted = _solve(a[:, every], b, [names[i] for i in every], np.full(every.size, np.inf))
        values, std = fitted.values[:len(cols)], fitted.std[:len(cols)]
        bound = np.maximum([floor_of[i] for i in cols], FRICTION_RELATIVE_ERROR * np.abs(values))
        excess = std / bound
        implausible = np.array([names[i].startswith("fl") and abs(v) > MAX_LOAD for i, v in zip(cols, values)])
        excess = np.where(implausible, np.inf, excess)
        if not np.isfinite(fitted.condition) or fitted.condition > MAX_CONDITION:
            excess = np.where(np.isfinite(excess), excess, np.inf)
        worst = int(np.argmax(excess))
        if excess[worst] <= 1.0 and fitted.condition <= MAX_CONDITION:
            break
        cols.pop(worst)
    return np.sort(np.concatenate([np.asarray(cols, dtype=int), always]).astype(int))


def _excited_columns(a: np.ndarray, b: np.ndarray, names: Sequence[str], limit: np.ndarray, n_rb: int,
                     fr: np.ndarray) -> np.ndarray:
    """Columns ``fr`` (friction, offsets) plus the rigid-body columns the data determines: start from all of
    them and drop, one at a time, the least determined (largest standard error over its bound, or the
    largest share of the weakest singular direction while the condition number is too high)."""
    rb = list(range(n_rb))
    while True:
        cols = np.concatenate([np.asarray(rb, dtype=int), fr]).astype(int)
        fitted = _solve(a[:, cols], b, [names[i] for i in cols], limit[cols])
        if not fitted.problem or not rb:
            return np.sort(cols)
        ratio = fitted.std[:len(rb)] / limit[rb]
        if fitted.condition > MAX_CONDITION or not np.all(np.isfinite(ratio)):
            scaled = a[:, cols] / np.maximum(np.linalg.norm(a[:, cols], axis=0), 1e-300)
            weakest = np.abs(np.linalg.svd(scaled, full_matrices=False)[2][-1][:len(rb)])
            rb.pop(int(np.argmax(weakest)))
        else:
            rb.pop(int(np.argmax(ratio)))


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
