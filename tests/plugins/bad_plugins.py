"""Misbehaving estimators for the benchmark's isolation tests (each fails a different way)."""

import time

import numpy as np

from impactid.estimators import Estimator
from impactid.estimators.momentum import MomentumObserver


class _Base(Estimator):
    needs = frozenset({"q", "qd", "tau_m"})
    method = "a misbehaving test plugin"

    def _update(self, sample):
        return np.zeros(self.model_.n_joints)


class Raises(_Base):
    id = "raises"

    def _run(self, log):
        raise RuntimeError("plugin bug")


class Exits(_Base):
    id = "exits"

    def _run(self, log):
        raise SystemExit(0)


class Sleeps(_Base):
    id = "sleeps"

    def _run(self, log):
        time.sleep(60)
        return np.zeros((log.n_samples, 3))


class WrongShape(_Base):
    id = "wrong-shape"

    def _run(self, log):
        return np.zeros((log.n_samples, 7))


class Writes(MomentumObserver):
    id = "writes"

    def _run(self, log):
        log.q[:] = 0.0  # corrupting the shared input must fail, not spread
        return super()._run(log)


class Nan(_Base):
    id = "nan"

    def _run(self, log):
        return np.full((log.n_samples, 3), np.nan)
