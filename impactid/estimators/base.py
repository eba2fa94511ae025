"""The estimator interface every built-in and plugin implements.

An estimator turns measurements into an external-torque residual.  It follows scikit-learn's rules:
every hyperparameter is an explicit keyword argument of ``__init__`` with a default, stored unchanged
under its own name; ``__init__`` does no other work; state is set in :meth:`Estimator.reset` from a
dynamics model and the sample period; :meth:`get_params` and :meth:`clone` round-trip.

Use::

    est = make("momentum", gain=60.0)
    est.reset(model, dt)                  # any impactid.model.RobotModel: planar3, a URDF robot
    r = est.run(log)                      # (N, n) for the whole log, vectorized
    est.reset(model, dt)
    est.warmup()                          # compile kernels before the first control tick
    r_k = est.update(log.sample(k))       # (n,) one control tick at a time

Sign convention: the residual estimates the external joint torque tau_ext = J^T F that the contact
applies to the robot (positive when it pushes the joint in its positive direction), in N m.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any, ClassVar

import numpy as np

from impactid.io.log import Log, Sample
from impactid.model.base import RobotModel

SIGNALS = ("q", "qd", "qdd", "tau_m", "base_wrench", "tau_j", "ft_wrench")
"""Measured signals an estimator may declare it needs (Table 3's "Needed measurements"): positions,
velocities, accelerations, motor torques (currents), a base force/torque sensor, link-side joint torques
and an in-chain force/torque sensor."""

OUTPUTS = ("joint_torque", "scalar", "joint_torque_and_force", "joint_torque_and_energy", "multi_contact")
"""What a residual is: one external torque per joint (N m); a scalar (detection only); the joint torques
followed by the external force (Fx, Fy, Fz) in N, world frame, from a base force/torque sensor; the joint
torques followed by a power residual (W) that must fire with them (a collision is declared when both do);
or, for multi-contact isolation, the joint torques, then the mismatch between them and what an in-chain
force/torque sensor predicts (n, N m: the torques of contacts before the sensor), then the force beyond
the sensor (Fx, Fy, Fz, N, world frame)."""


def as_step_vector(value: Any) -> np.ndarray:
    """``value`` as what a sealed compiled step takes: a writeable contiguous float64 vector (a copy when it is
    read-only or of another type; an empty one for anything but a vector, which the step refuses by its length)."""
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.ndim != 1:
        return np.zeros(0)
    return arr if arr.flags.writeable else arr.copy()


def output_width(output: str, n: int) -> int:
    """Columns of a residual of kind ``output`` for ``n`` joints."""
    return {"scalar": 1, "joint_torque": n, "joint_torque_and_force": n + 3, "joint_torque_and_energy": n + 1,
            "multi_contact": 2 * n + 3}[output]


class Estimator:
    """Base class of external-torque estimators.

    Subclasses set the class attributes, take their hyperparameters as keyword arguments of
    ``__init__`` (stored unchanged), and implement :meth:`_reset_state`, :meth:`_update` and,
    where the maths allows, a vectorized :meth:`_run`.

    Attributes
    ----------
    id : str
        Registry id.
    needs : frozenset of str
        Signals that must be measured (subset of :data:`SIGNALS`).
    uses : frozenset of str
        Signals used when present but not required.
    method : str
        One-line description of the method (Table 3's "Method" row).
    output : str
        ``"joint_torque"`` (residual of shape (N, n)), ``"scalar"`` (shape (N, 1)),
        ``"joint_torque_and_force"`` (shape (N, n + 3): torques, then Fx, Fy, Fz),
        ``"joint_torque_and_energy"`` (shape (N, n + 1)) or ``"multi_contact"`` (shape (N, 2 n + 3));
        see :data:`OUTPUTS`.
    localization : str
        How the shared stage locates this estimator's contacts: ``"auto"`` (the planar closed forms, the
        line of action, the particle filter) or ``"cpf"`` (the contact particle filter on every link).
    """

    id: ClassVar[str] = ""
    needs: ClassVar[frozenset[str]] = frozenset({"q", "qd", "tau_m"})
    uses: ClassVar[frozenset[str]] = frozenset()
    method: ClassVar[str] = ""
    output: ClassVar[str] = "joint_torque"
    localization: ClassVar[str] = "auto"

    # ------------------------------------------------------------ parameters
    @classmethod
    def _param_names(cls) -> list[str]:
        if cls.__init__ is object.__init__:
            return []  # no hyperparameters
        sig = inspect.signature(cls.__init__)
        names = []
        for name, par in sig.parameters.items():
            if name == "self":
                continue
            if par.kind in (par.VAR_POSITIONAL, par.VAR_KEYWORD):
                raise TypeError(f"{cls.__name__}.__init__ must take explicit keyword arguments only")
            names.append(name)
        return names

    def get_params(self) -> dict[str, Any]:
        """Hyperparameters as given to ``__init__``."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> "Estimator":
        """Set hyperparameters; an unknown name is an error naming it.  Call :meth:`reset` after."""
        valid = set(self._param_names())
        for name, value in params.items():
            if name not in valid:
                raise ValueError(f"{self.id or type(self).__name__}: unknown parameter {name!r}")
            setattr(self, name, value)
        return self

    def clone(self) -> "Estimator":
        """A new, un-reset estimator with the same hyperparameters."""
        return type(self)(**self.get_params())

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    # ----------------------------------------------------------------- state
    @property
    def n_outputs(self) -> int:
        """Width of the residual: the number of joints, or 1 for a scalar residual."""
        self._require_reset()
        return output_width(self.output, self.model_.n_joints)

    def reset(self, model: RobotModel, dt: float) -> "Estimator":
        """Forget all history and prepare for a run with ``model`` at sample period ``dt`` (s)."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"{self.id}: sample period must be a positive number of seconds, got {dt!r}")
        if not isinstance(model, RobotModel):
            raise TypeError(f"{self.id}: reset needs an impactid.model.RobotModel, got {type(model).__name__}")
        self.model_ = model
        self.dt_ = float(dt)
        self._load_friction = model.friction if model.friction.load_active else None  # checked once per run
        self._delay_cache: float | None = None
        self._step = None  # a subclass's _reset_state may set a compiled step, or its factory (see update)
        self._step_factory = None
        self._reset_state()
        return self

    def warmup(self) -> "Estimator":
        """Run a few updates on a synthetic sample and reset, so the first real control tick does not pay
        for compilation or first-call caches.  Call it after :meth:`reset`."""
        self._require_reset()
        n = self.model_.n_joints
        zeros = np.zeros(n)
        wants = self.needs | self.uses
        gravity = self.model_.gravity_torque(zeros)
        sample = Sample(t=0.0, q=zeros, qd=zeros, qdd=zeros if "qdd" in wants else None, tau_m=gravity,
                        base_wrench=np.zeros(6 if not self.model_.planar else 3) if "base_wrench" in self.needs else None,
                        tau_j=gravity if "tau_j" in wants else None,
                        ft_wrench=np.zeros(6) if "ft_wrench" in wants else None,
                        ft_link=n if "ft_wrench" in wants else None)
        for _ in range(3):
            self.update(sample)
        self._reset_state()
        return self

    def _require_reset(self) -> None:
        if not hasattr(self, "model_"):
            raise RuntimeError(f"{self.id or type(self).__name__}: call reset(model, dt) first")

    def _reset_state(self) -> None:
        """Set the streaming state to its initial value (subclasses)."""

    # ----------------------------------------------------------------- running
    def check_log(self, log: Log) -> None:
        """Raise ValueError if ``log`` lacks a signal this estimator needs, or has another sample period."""
        missing = sorted(self.needs - log.measured)
        if missing:
            raise ValueError(f"{self.id}: the log does not measure {', '.join(missing)}")
        self._require_reset()
        if log.n_joints != self.model_.n_joints:
            raise ValueError(f"{self.id}: the log has {log.n_joints} joints, the model ({self.model_.robot}) has "
                             f"{self.model_.n_joints}")
        if not log.uniform:
            raise ValueError(f"{self.id}: the log's clock jitters by {100 * log.jitter:.1f} % of its period; "
                             "resample it first (Log.resampled())")
        if log.n_samples > 1 and abs(log.dt - self.dt_) > 1e-6 * self.dt_:
            raise ValueError(f"{self.id}: log sampled at {log.dt!r} s, estimator reset for {self.dt_!r} s")

    def update(self, sample: Sample) -> np.ndarray:
        """Process one sample and return the residual at it.

        Parameters
        ----------
        sample : Sample
            The measurements of one control tick.

        Returns
        -------
        numpy.ndarray, shape (n_outputs,)
            External joint torques in N m (or the scalar residual in W for a scalar estimator).
        """
        step = self._step
        if step is None and self._step_factory is not None:  # the first streaming update loads the step
            step = self._step = self._step_factory()
            self._step_factory = None
        if step is not None:  # one compiled call: state in self._step_state, the model's terms compiled
            out = self._step_out
            try:
                status = step(self._step_state, sample.q, sample.qd, getattr(sample, self._step_torque), out)
            except TypeError:  # not float64 vectors (lists, another dtype, a missing signal): convert or say why
                status = step(self._step_state, *self._step_inputs(sample), out)
            if status == 4:  # the step's first sample needs Python (a Riccati solve, say): then the step again
                self._step_start(sample)
                status = step(self._step_state, *self._step_inputs(sample), out)
            if status == 0:
                return out.copy()
            if status == 3:
                n = self.model_.n_joints
                raise ValueError(f"{self.id}: a sample needs {n} values of q, qd and {self._step_torque}, got "
                                 f"{np.shape(sample.q)}, {np.shape(sample.qd)}, "
                                 f"{np.shape(getattr(sample, self._step_torque))}")
            self._raise_non_finite(sample)  # the step refused it before changing any state
        self._require_reset()
        if self._load_friction is not None:
            sample = dataclasses.replace(sample, tau_m=self._load_friction.transmitted(sample.tau_m, sample.qd))
        out = self._update(sample)
        if not math.isfinite(sum(out.tolist())):  # 0.2 µs; numpy's sum on a few entries costs 0.9
            self._raise_non_finite(sample)
        return out

    # A compiled step (set by a subclass's _reset_state, after reset has cleared it): ``self._step(state, q, qd,
    # tau, out) -> status`` sealed to float64 vectors (impactid.util.jit.seal), ``self._step_state`` its one state
    # array (parameters, history, scratch), ``self._step_out`` the residual it writes, ``self._step_torque`` the
    # sample's torque field.  Status 0: done; 1: a non-finite input, 2: a non-finite residual (the state is left
    # as it was: call update again with a good sample, or reset); 3: the vectors do not have n entries.
    _step: Any = None
    _step_factory: Any = None  # a callable returning the step, called at the first streaming update
    _step_torque = "tau_m"

    def _own_update(self, owner: type, *names: str) -> bool:
        """Whether ``_update`` (and the other methods ``names``) are those of ``owner``, the class whose compiled
        step reproduces them: a subclass that changes the Python update must not stream through its parent's step."""
        return all(getattr(type(self), name) is getattr(owner, name) for name in ("_update", *names))

    def _step_start(self, sample: Sample) -> None:
        """Prepare the compiled step's state at its first sample (for a step that returns status 4)."""
        raise NotImplementedError

    def _step_inputs(self, sample: Sample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd and the torque of ``sample`` as contiguous float64 vectors, for the compiled step."""
        tau = getattr(sample, self._step_torque, None)
        if tau is None:
            raise ValueError(f"{self.id}: the sample has no {self._step_torque!r}")
        out = [as_step_vector(value) for value in (sample.q, sample.qd, tau)]
        return out[0], out[1], out[2]

    def update_arrays(self, t: float, q: Any, qd: Any, tau_m: Any) -> np.ndarray:
        """:meth:`update` from the vectors a control loop holds (no :class:`Sample` to build when the estimator
        streams through a compiled step on the motor torque; otherwise ``update(Sample(...))``).  The same residual,
        the same errors."""
        step = self._step
        if step is None and self._step_factory is not None:
            step = self._step = self._step_factory()
            self._step_factory = None
        if step is not None and self._step_torque == "tau_m":
            out = self._step_out
            try:
                status = step(self._step_state, q, qd, tau_m, out)
            except TypeError:
                status = -1
            if status == 0:
                return out.copy()
        return self.update(Sample(t=t, q=np.asarray(q, dtype=float), qd=np.asarray(qd, dtype=float), qdd=None,
                                  tau_m=np.asarray(tau_m, dtype=float)))

    def _raise_non_finite(self, sample: Sample) -> None:
        self._check_sample(sample, hint="; call reset() to restart")
        raise ValueError(f"{self.id}: the residual became non-finite at t={sample.t!r}")

    def _check_sample(self, sample: Sample, hint: str = "") -> None:
        """Raise a ValueError naming the first non-finite input of ``sample`` (call it before any state
        changes in estimators whose state a NaN would poison)."""
        from impactid.model.kernels import all_finite

        q, qd, tau = sample.q, sample.qd, sample.tau_m
        if (isinstance(q, np.ndarray) and isinstance(qd, np.ndarray) and isinstance(tau, np.ndarray) and q.dtype == qd.dtype
                == tau.dtype == np.float64 and q.flags.writeable and qd.flags.writeable and tau.flags.writeable
                and all_finite(q, qd, tau) and (sample.qdd is None or np.isfinite(sample.qdd).all())
                and (sample.base_wrench is None or np.isfinite(sample.base_wrench).all())
                and (sample.tau_j is None or np.isfinite(sample.tau_j).all())
                and (sample.ft_wrench is None or np.isfinite(sample.ft_wrench).all())):
            return
        for name in SIGNALS:
            value = getattr(sample, name, None)
            if value is not None and not np.all(np.isfinite(value)):
                raise ValueError(f"{self.id}: non-finite input {name!r} at t={sample.t!r}{hint}")

    def _update(self, sample: Sample) -> np.ndarray:
        raise NotImplementedError

    def run(self, log: Log) -> np.ndarray:
        """Residual over a whole log, from the reset state (equal to streaming :meth:`update`).

        The state is reset first, so ``run`` gives the same answer however often it is called.

        Parameters
        ----------
        log : Log
            Measurements, uniformly sampled at the period given to :meth:`reset`.

        Returns
        -------
        numpy.ndarray, shape (N, n_outputs)
        """
        self.check_log(log)
        self._reset_state()
        out = self._run(self.transmitted(log))
        self._reset_state()
        return out

    def transmitted(self, log: Log) -> Log:
        """``log`` with its motor torque less the model's load-dependent friction (the log itself when the
        model has none); :meth:`run` and :meth:`update` apply it before the estimator sees the torque."""
        friction = self.model_.friction
        if not friction.load_active:
            return log
        return dataclasses.replace(log, tau_m=friction.transmitted(log.tau_m, log.qd))

    def _run(self, log: Log) -> np.ndarray:
        """Default batch: the streaming update, sample by sample (the torque already transmitted)."""
        out = np.empty((log.n_samples, self.n_outputs))
        for k in range(log.n_samples):
            out[k] = self._update(log.sample(k))
        return out

    def detection_baseline(self, residual: np.ndarray) -> np.ndarray | None:
        """The centre of adaptive thresholds for ``residual`` (this estimator's own, (N, m)), or None for fixed
        thresholds about zero.  It must be causal (row k from rows <= k).  The stage then detects where
        |residual - baseline| exceeds the thresholds (the bands' offset) and identifies from the residual
        less the baseline frozen at the detection; the bench sets the thresholds from the collision-free
        runs' |residual - baseline|."""
        return None

    def identification_residual(self, log: Log) -> np.ndarray | None:
        """An offline (non-causal) estimate of tau_ext (N, n_outputs) with no lag that the shared stage uses
        to identify each detected event (detection always uses the causal :meth:`run`), or None.  See
        :mod:`impactid.estimators.smoother`."""
        return None

    @classmethod
    def method_for(cls, params: dict[str, Any]) -> str:
        """The method text (Table 3's Method row) of an instance with these hyperparameters; ``method`` by
        default (an estimator whose hyperparameters change the method, like ``kalman``'s ``design``, says so)."""
        return cls.method

    @classmethod
    def declares_residual_dynamics(cls) -> bool:
        """Whether the class says how its residual follows tau_ext (overrides :meth:`residual_matrices`,
        :meth:`residual_system` or :meth:`residual_delay`); without it the delay is taken as zero."""
        return any(getattr(cls, name) is not getattr(Estimator, name)
                   for name in ("residual_matrices", "residual_system", "residual_delay"))

    def residual_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Dynamics from the true external torque to the residual as discrete state-space matrices
        (A, B, C, D) at the sample period, or None.

        Only for estimators whose residual is a linear (or linearized) function of tau_ext.  Inputs are
        the n joint torques (then the 3 force components for a joint-torque-and-force residual).
        """
        return None

    def residual_system(self) -> Any:
        """:meth:`residual_matrices` as a python-control ``StateSpace`` (discrete, sample period dt), or None."""
        matrices = self.residual_matrices()
        if matrices is None:
            return None
        import control

        a, b, c, d = matrices
        return control.ss(a, b, c, d, dt=self.dt_)

    def residual_delay(self) -> float:
        """Low-frequency group delay of the residual behind tau_ext, in s (0 without residual dynamics).

        A low-pass residual of a slowly varying torque is that torque delayed by this much (1/K for a
        first-order observer of gain K), so the shared stage pairs the residual with the pose that long
        ago.  Computed once per :meth:`reset`.
        """
        self._require_reset()
        if self._delay_cache is None:
            matrices = self.residual_matrices()
            if matrices is None and type(self).residual_system is not Estimator.residual_system:
                system = self.residual_system()  # a plugin that gives a python-control system instead
                matrices = None if system is None else (system.A, system.B, system.C, system.D)
            if matrices is None:
                self._delay_cache = 0.0
            else:
                omega = 1e-3 / self.dt_  # well below every bandwidth here
                diag = np.diagonal(frequency_response(matrices, self.dt_, np.array([omega]))[0])
                self._delay_cache = float(np.mean(-np.angle(diag) / omega))
        return self._delay_cache


def frequency_response(
    matrices: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | Any, dt: float, omega: np.ndarray
) -> np.ndarray:
    """Frequency response C (zI - A)^-1 B + D of a discrete state-space system at z = exp(j omega dt).

    Parameters
    ----------
    matrices : tuple (A, B, C, D) or control.StateSpace
        Discrete-time system with sample period ``dt``.
    dt : float
        Sample period in s.
    omega : numpy.ndarray, shape (F,)
        Angular frequencies in rad/s.

    Returns
    -------
    numpy.ndarray of complex, shape (F, n_outputs, n_inputs)
    """
    if not isinstance(matrices, tuple):
        matrices = (matrices.A, matrices.B, matrices.C, matrices.D)
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in matrices)
    z = np.exp(1j * np.asarray(omega, dtype=float) * dt)
    if a.size == 0:
        return np.broadcast_to(d.astype(complex), (len(z),) + d.shape).copy()
    eye = np.eye(a.shape[0])
    resolvent = np.linalg.solve(z[:, None, None] * eye - a, np.broadcast_to(b.astype(complex), (len(z),) + b.shape))
    return np.einsum("ij,fjk->fik", c, resolvent) + d
