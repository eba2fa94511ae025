"""The estimator interface every built-in and plugin implements.

An estimator turns measurements into an external-torque residual.  It follows scikit-learn's rules:
every hyperparameter is an explicit keyword argument of ``__init__`` with a default, stored unchanged
under its own name; ``__init__`` does no other work; state is set in :meth:`Estimator.reset` from a
dynamics model and the sample period; :meth:`get_params` and :meth:`clone` round-trip.

Use::

    est = make("momentum", gain=60.0)
    est.reset(model, dt)
    r = est.run(log)                      # (N, n) for the whole log, vectorized
    est.reset(model, dt)
    r_k = est.update(log.sample(k))       # (n,) one control tick at a time
"""

from __future__ import annotations

import inspect
import math
from typing import Any, ClassVar

import numpy as np

from impactid.log import Log, Sample
from impactid.model.planar3 import Planar3Model

SIGNALS = ("q", "qd", "qdd", "tau_m", "base_wrench")
"""Measured signals an estimator may declare it needs (Table 3's "Needed measurements")."""

OUTPUTS = ("joint_torque", "scalar", "joint_torque_and_force")
"""What a residual is: one external torque per joint (N m); a scalar (detection only); or the joint
torques followed by the planar external force (Fx, Fz) in N, from a base force/torque sensor."""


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
        ``"joint_torque"`` (residual of shape (N, n)), ``"scalar"`` (shape (N, 1)) or
        ``"joint_torque_and_force"`` (shape (N, n + 2): torques, then Fx, Fz).
    """

    id: ClassVar[str] = ""
    needs: ClassVar[frozenset[str]] = frozenset({"q", "qd", "tau_m"})
    uses: ClassVar[frozenset[str]] = frozenset()
    method: ClassVar[str] = ""
    output: ClassVar[str] = "joint_torque"

    # ------------------------------------------------------------ parameters
    @classmethod
    def _param_names(cls) -> list[str]:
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
        n = self.model_.n_joints
        return {"scalar": 1, "joint_torque": n, "joint_torque_and_force": n + 2}[self.output]

    def reset(self, model: Planar3Model, dt: float) -> "Estimator":
        """Forget all history and prepare for a run with ``model`` at sample period ``dt`` (s)."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"{self.id}: sample period must be a positive number of seconds, got {dt!r}")
        self.model_ = model
        self.dt_ = float(dt)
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
        if log.n_samples > 1 and abs(log.dt - self.dt_) > 1e-9 * self.dt_:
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
        self._require_reset()
        out = self._update(sample)
        if not math.isfinite(float(out.sum())):
            self._raise_non_finite(sample)
        return out

    def _raise_non_finite(self, sample: Sample) -> None:
        self._check_sample(sample, hint="; call reset() to restart")
        raise ValueError(f"{self.id}: the residual became non-finite at t={sample.t!r}")

    def _check_sample(self, sample: Sample, hint: str = "") -> None:
        """Raise a ValueError naming the first non-finite input of ``sample`` (call it before any state
        changes in estimators whose state a NaN would poison)."""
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
        out = self._run(log)
        self._reset_state()
        return out

    def _run(self, log: Log) -> np.ndarray:
        """Default batch: the streaming update, sample by sample."""
        out = np.empty((log.n_samples, self.n_outputs))
        for k in range(log.n_samples):
            out[k] = self._update(log.sample(k))
        return out

    def residual_system(self) -> Any:
        """Dynamics from the true external torque to the residual as a python-control system, or None.

        Only for estimators whose residual is a linear (or linearized) function of tau_ext.
        """
        return None

    def residual_delay(self) -> float:
        """Low-frequency group delay of the residual behind tau_ext, in s (0 without a residual system).

        A low-pass residual of a slowly varying torque is that torque delayed by this much (1/K for a
        first-order observer of gain K), so the shared stage pairs the residual with the pose that long ago.
        """
        system = self.residual_system()
        if system is None:
            return 0.0
        omega = 1e-3 / self.dt_  # well below every bandwidth here
        diag = np.diagonal(frequency_response(system, self.dt_, np.array([omega]))[0])
        return float(np.mean(-np.angle(diag) / omega))


def frequency_response(system: Any, dt: float, omega: np.ndarray) -> np.ndarray:
    """Frequency response C (zI - A)^-1 B + D of a discrete state-space system at z = exp(j omega dt).

    Parameters
    ----------
    system : control.StateSpace
        Discrete-time system with sample period ``dt``.
    dt : float
        Sample period in s.
    omega : numpy.ndarray, shape (F,)
        Angular frequencies in rad/s.

    Returns
    -------
    numpy.ndarray of complex, shape (F, n_outputs, n_inputs)
    """
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (system.A, system.B, system.C, system.D))
    out = np.empty((len(omega), d.shape[0], d.shape[1]), dtype=complex)
    for i, w in enumerate(np.asarray(omega, dtype=float)):
        z = np.exp(1j * w * dt)
        out[i] = c @ np.linalg.solve(z * np.eye(a.shape[0]) - a, b) + d if a.size else d
    return out
