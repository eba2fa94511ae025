"""Reference joint motions: trapezoidal-acceleration profiles (the paper's law of motion), sums of sinusoids,
band-limited Fourier series (exciting trajectories for calibration) and recorded motions.

Trapezoidal profiles:

A move from ``q_a`` to ``q_b`` in time ``T`` follows q(t) = q_a + (q_b - q_a) s(t / T), where the
normalized law s has a trapezoidal acceleration: it ramps up over a fraction ``ramp`` of the move,
holds over ``hold``, ramps down over ``ramp``, cruises at constant speed, then mirrors to a stop.
The acceleration is continuous (the jerk is piecewise constant), and q, q_dot, q_ddot are exact
piecewise polynomials.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any
from functools import lru_cache

import numpy as np
from scipy.interpolate import PPoly


@lru_cache(maxsize=32)
def _law(ramp: float, hold: float) -> tuple[PPoly, PPoly, PPoly]:
    """Normalized law s(u), s'(u), s''(u) on u in [0, 1] with s(0)=0, s(1)=1 and zero end speeds."""
    if ramp <= 0 or hold < 0 or 2 * (2 * ramp + hold) > 1 + 1e-12:
        raise ValueError(f"invalid trapezoid fractions ramp={ramp}, hold={hold} (need 2*(2*ramp+hold) <= 1)")
    t1, t2 = ramp, ramp + hold
    t3 = 2 * ramp + hold
    v_cruise = 1.0 / (1.0 - t3)
    peak = v_cruise / (ramp + hold)
    knots = [0.0, t1, t2, t3, 1 - t3, 1 - t2, 1 - t1, 1.0]
    values = [0.0, peak, peak, 0.0, 0.0, -peak, -peak, 0.0]
    # Remove zero-length pieces (hold == 0 or no cruise) while keeping the shape.
    pts = [(knots[0], values[0])]
    for k, v in zip(knots[1:], values[1:]):
        if k - pts[-1][0] > 1e-15:
            pts.append((k, v))
        else:
            pts[-1] = (pts[-1][0], v)
    x = np.array([p[0] for p in pts])
    y = np.array([p[1] for p in pts])
    slope = np.diff(y) / np.diff(x)
    acc = PPoly(np.vstack([slope, y[:-1]]), x)
    vel = acc.antiderivative()
    pos = vel.antiderivative()
    return pos, vel, acc


@dataclass(frozen=True)
class Move:
    """One synchronized move of all joints.

    Parameters
    ----------
    goal : tuple of float
        Target joint angles in rad, shape (n,).
    duration : float
        Duration of the move in s.
    dwell : float
        Time to rest at the goal after the move, in s.
    """

    goal: tuple[float, ...]
    duration: float
    dwell: float = 0.0


@dataclass(frozen=True)
class TrapezoidalTrajectory:
    """A sequence of trapezoidal-acceleration moves from ``start``.

    Parameters
    ----------
    start : tuple of float
        Initial joint angles in rad, shape (n,).
    moves : tuple of Move
        The moves, executed one after the other.
    delay : float
        Rest at ``start`` before the first move, in s.
    ramp, hold : float
        Fractions of each move spent ramping and holding the acceleration (see module docstring).
    """

    start: tuple[float, ...]
    moves: tuple[Move, ...]
    delay: float = 0.0
    ramp: float = 0.125
    hold: float = 0.125

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference q, q_dot, q_ddot at times ``t``.

        Parameters
        ----------
        t : array_like, shape (N,)
            Times in s.

        Returns
        -------
        tuple of numpy.ndarray, each shape (N, n)
            Positions (rad), velocities (rad/s), accelerations (rad/s^2).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = len(self.start)
        q = np.tile(np.asarray(self.start, dtype=float), (t.size, 1))
        qd = np.zeros((t.size, n))
        qdd = np.zeros((t.size, n))
        pos, vel, acc = _law(self.ramp, self.hold)
        t0 = self.delay
        here = np.asarray(self.start, dtype=float)
        for move in self.moves:
            goal = np.asarray(move.goal, dtype=float)
            span = goal - here
            u = (t - t0) / move.duration
            active = (u >= 0) & (u <= 1)
            after = u > 1
            ua = u[active]
            q[active] = here + np.outer(pos(ua), span)
            qd[active] = np.outer(vel(ua), span) / move.duration
            qdd[active] = np.outer(acc(ua), span) / move.duration**2
            q[after] = goal
            qd[after] = 0.0
            qdd[after] = 0.0
            t0 += move.duration + move.dwell
            here = goal
        return q, qd, qdd

    @property
    def end_time(self) -> float:
        """Time at which the last move and its dwell end, in s."""
        return self.delay + sum(m.duration + m.dwell for m in self.moves)

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {
            "kind": "trapezoidal", "start": list(self.start), "delay": self.delay, "ramp": self.ramp, "hold": self.hold,
            "moves": [{"goal": list(m.goal), "duration": m.duration, "dwell": m.dwell} for m in self.moves],
        }


def _smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic 0 -> 1 on u in [0, 1] with zero first and second derivatives at both ends, and its derivatives."""
    u = np.clip(u, 0.0, 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4, 60 * u - 180 * u**2 + 120 * u**3


@dataclass(frozen=True)
class SinusoidTrajectory:
    """An exciting trajectory for calibration: a sum of sinusoids about ``start``, faded in and out.

    q_i(t) = start_i + s(t) sum_k A_ik (sin(w_k t + p_ik) - sin p_ik), with s a quintic window that
    rises over ``fade`` seconds and falls over the last ``fade`` seconds, so the motion starts and ends
    at rest at ``start``.  Amplitudes, frequencies and phases are explicit, so the trajectory is exact
    and reproducible.

    Parameters
    ----------
    start : tuple of float
        Centre pose, rad.
    amplitudes : tuple of tuple of float
        A_ik, rad: one row per joint, one entry per frequency.
    frequencies_hz : tuple of float
        w_k / (2 pi), Hz.
    phases : tuple of tuple of float
        p_ik, rad.
    duration : float
        Length of the motion, s.
    fade : float
        Length of the fade-in and fade-out, s.
    """

    start: tuple[float, ...]
    amplitudes: tuple[tuple[float, ...], ...]
    frequencies_hz: tuple[float, ...]
    phases: tuple[tuple[float, ...], ...]
    duration: float = 10.0
    fade: float = 1.0

    @property
    def end_time(self) -> float:
        """End of the motion, s."""
        return self.duration

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference q, q_dot, q_ddot at times ``t`` (each (N, n))."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        amp = np.asarray(self.amplitudes, dtype=float)  # (n, K)
        w = 2 * np.pi * np.asarray(self.frequencies_hz, dtype=float)  # (K,)
        ph = np.asarray(self.phases, dtype=float)  # (n, K)
        arg = t[:, None, None] * w[None, None, :] + ph[None]
        h = np.sum(amp * (np.sin(arg) - np.sin(ph)), axis=-1)
        hd = np.sum(amp * w * np.cos(arg), axis=-1)
        hdd = np.sum(-amp * w**2 * np.sin(arg), axis=-1)
        up, up_d, up_dd = _smoothstep(t / self.fade)
        down, down_d, down_dd = _smoothstep((self.duration - t) / self.fade)
        s = up * down
        sd = (up_d * down - up * down_d) / self.fade
        sdd = (up_dd * down - 2 * up_d * down_d + up * down_dd) / self.fade**2
        inside = (t >= 0) & (t <= self.duration)
        s, sd, sdd = (np.where(inside, x, 0.0) for x in (s, sd, sdd))
        q = np.asarray(self.start) + s[:, None] * h
        qd = sd[:, None] * h + s[:, None] * hd
        qdd = sdd[:, None] * h + 2 * sd[:, None] * hd + s[:, None] * hdd
        return q, qd, qdd

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {
            "kind": "sinusoids", "start": list(self.start), "amplitudes": [list(a) for a in self.amplitudes],
            "frequencies_hz": list(self.frequencies_hz), "phases": [list(p) for p in self.phases],
            "duration": self.duration, "fade": self.fade,
        }


@dataclass(frozen=True)
class FourierTrajectory:
    """A band-limited periodic exciting trajectory (Swevers, Ganseman, Tukel, De Schutter and Van Brussel, IEEE
    Trans. Robotics and Automation 1997): per joint i,

        q_i(t) = c_i + sum_l [ a_il / (w l) sin(w l t) - b_il / (w l) cos(w l t) ],   w = 2 pi base_hz,

    so q_dot_i = sum_l a_il cos(w l t) + b_il sin(w l t) and q_ddot_i = w sum_l l (b_il cos(w l t) - a_il sin(w l t)).
    With sum_l a_il = 0 and sum_l l b_il = 0 (what :mod:`impactid.calibration.excitation` designs) the motion starts
    and ends every period at rest with zero acceleration; past ``duration`` it holds still.

    Parameters
    ----------
    offset : tuple of float
        c_i, rad.
    a, b : tuple of tuple of float
        a_il and b_il, rad/s: one row per joint, one entry per harmonic l = 1..L.
    base_hz : float
        w / (2 pi), Hz: the period is 1 / base_hz.
    duration : float
        Length of the motion, s (a whole number of periods).
    """

    offset: tuple[float, ...]
    a: tuple[tuple[float, ...], ...]
    b: tuple[tuple[float, ...], ...]
    base_hz: float
    duration: float

    @property
    def end_time(self) -> float:
        """End of the motion, s."""
        return self.duration

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference q, q_dot, q_ddot at times ``t`` (each (N, n)); at rest at its start pose outside
        [0, duration]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        inside = (t >= 0) & (t <= self.duration)
        tt = np.where(inside, t, 0.0)
        a, b = np.asarray(self.a, dtype=float), np.asarray(self.b, dtype=float)  # (n, L)
        w = 2 * np.pi * self.base_hz
        harm = np.arange(1, a.shape[1] + 1)
        arg = w * harm[None, :] * tt[:, None]  # (N, L)
        sin, cos = np.sin(arg), np.cos(arg)
        q = np.asarray(self.offset) + (sin @ (a / (w * harm)).T) - (cos @ (b / (w * harm)).T)
        qd = cos @ a.T + sin @ b.T
        qdd = w * (cos @ (b * harm).T - sin @ (a * harm).T)
        qd[~inside] = 0.0
        qdd[~inside] = 0.0
        return q, qd, qdd

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {"kind": "fourier", "offset": list(self.offset), "a": [list(r) for r in self.a],
                "b": [list(r) for r in self.b], "base_hz": self.base_hz, "duration": self.duration}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "FourierTrajectory":
        """Inverse of :meth:`to_dict` (strict: the keys, their shapes, finite numbers, a positive base frequency
        and duration)."""
        if not isinstance(data, dict) or data.get("kind") != "fourier":
            raise ValueError("a Fourier trajectory must be a table with kind = 'fourier'")
        unknown = sorted(set(data) - {"kind", "offset", "a", "b", "base_hz", "duration"})
        if unknown:
            raise ValueError(f"unknown Fourier trajectory key {unknown[0]!r}")
        try:
            offset = np.asarray(data["offset"], dtype=float)
            a, b = np.asarray(data["a"], dtype=float), np.asarray(data["b"], dtype=float)
            base, duration = float(data["base_hz"]), float(data["duration"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"a Fourier trajectory needs offset, a, b, base_hz and duration ({exc})") from None
        if offset.ndim != 1 or a.ndim != 2 or a.shape != b.shape or a.shape[0] != offset.size:
            raise ValueError("a Fourier trajectory's a and b must be one row per joint of offset, of equal length")
        if not (np.all(np.isfinite(offset)) and np.all(np.isfinite(a)) and np.all(np.isfinite(b))
                and np.isfinite(base) and base > 0 and np.isfinite(duration) and duration > 0):
            raise ValueError("a Fourier trajectory's numbers must be finite, its base_hz and duration positive")
        return cls(offset=tuple(offset.tolist()), a=tuple(map(tuple, a.tolist())), b=tuple(map(tuple, b.tolist())),
                   base_hz=base, duration=duration)


@dataclass(frozen=True)
class RecordedTrajectory:
    """A real robot's recorded joint motion as a reference: a cubic smoothing spline through its samples.

    The spline (``scipy.interpolate.make_smoothing_spline``, its smoothing chosen by generalized
    cross-validation per joint) passes near the recorded positions without their quantization, so its
    velocity and acceleration are smooth enough for a computed-torque controller to track.  Time starts at
    the first sample (0 s); past the last sample the reference holds still.

    Parameters
    ----------
    t : tuple of float
        Sample times, s, strictly increasing (any clock; shifted to start at 0).
    q : tuple of tuple of float
        Recorded positions, rad, one row per sample.
    """

    t: tuple[float, ...]
    q: tuple[tuple[float, ...], ...]

    @property
    def end_time(self) -> float:
        """Duration of the recording, s."""
        return float(self.t[-1] - self.t[0])

    def _splines(self) -> tuple[Any, ...]:
        return _recorded_splines(self.t, self.q)

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference q, q_dot, q_ddot at times ``t`` (each (N, n)); held at the last sample after the end."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.end_time)
        splines = self._splines()
        q = np.column_stack([s(t) for s in splines])
        qd = np.column_stack([s.derivative(1)(t) for s in splines])
        qdd = np.column_stack([s.derivative(2)(t) for s in splines])
        return q, qd, qdd

    def to_dict(self) -> dict[str, object]:
        """Plain-data form (the samples themselves)."""
        return {"kind": "recorded", "t": list(self.t), "q": [list(row) for row in self.q]}


@lru_cache(maxsize=8)
def _recorded_splines(t: tuple[float, ...], q: tuple[tuple[float, ...], ...]) -> tuple[Any, ...]:
    from scipy.interpolate import make_smoothing_spline

    times = np.asarray(t, dtype=float) - t[0]
    values = np.asarray(q, dtype=float)
    return tuple(make_smoothing_spline(times, values[:, j]) for j in range(values.shape[1]))
