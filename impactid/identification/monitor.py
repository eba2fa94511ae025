"""The shared stage online: a streaming monitor that detects, isolates and identifies as samples arrive.

:class:`Monitor` runs an estimator's streaming ``update`` per sample and an incremental copy of
:func:`impactid.identification.detect.detect`, and emits what :func:`impactid.identification.identify_log`
would report for the same log, as soon as the samples that decide it have arrived:

- a **detection** when an excursion above the thresholds has lasted ``min_duration`` (``need`` samples:
  ``max(1, round(min_duration / dt))``, 5 at 1 kHz with the default stage).  Its ``t_detect`` is the first
  sample of the excursion, as offline; it is known ``need - 1`` samples later.  Its link is provisional: the
  paper's rule (last joint whose median residual exceeds its threshold) over those ``need`` samples;
- the **identification** (link, point, force, status: the offline event) when the event ends: every channel
  has stayed below ``release x threshold`` for ``release_duration`` (``quiet_need`` samples, 30 at 1 kHz).
  The event's samples are ``[start, stop)`` with ``stop`` the first quiet sample, as offline; it is known
  ``quiet_need - 1`` samples after ``stop``.  At the end of a stream, :meth:`Monitor.finish` closes an open
  event as ``identify_log`` closes it at the end of a log.

The identification runs the offline stage (:func:`impactid.identification.stage.analyze`'s per-event
solver) on the buffered slice of the event, inside the :meth:`Monitor.step` at which the event closes (or, with
``identify_in="process"``, in a worker process, reported by the first step after it is done): its
cost (a closed form on the planar arm, a line of action or a contact particle filter on an n-DoF robot) is
paid once per event, amortised over the event's samples (that one step takes the solver's time: on the
order of milliseconds for the closed form and the line of action, far longer for a particle filter), and
every other step costs the estimator's update plus a few comparisons and appends.

What differs from ``identify_log`` on the same log: the residual is the estimator's streaming ``update``,
which equals its vectorized ``run`` to rounding (1e-14 to 1e-12 N m seen), so forces and points agree to rounding,
not bit for bit; indices, times, links and statuses are the same.  One-sample sensor glitches are not
found or repaired (``identify_log`` finds them with statistics of the whole log); an event's
``n_events`` counts the events so far, not the log's total; state-dependent threshold bands, estimators
that identify with an offline smoother (``*-rts``), detect against adaptive thresholds (Zurlo 2023) or need
joint-torque or force/torque sensors (Iskandar 2021) are refused.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from impactid.estimators.base import Estimator
from impactid.identification.detect import Detection, calibrate_thresholds
from impactid.identification.planar import Prior
from impactid.identification.stage import Event, StageConfig, _one
from impactid.io.log import Sample
from impactid.model.base import RobotModel

KINDS = ("detection", "identification")
IDENTIFY_IN = ("step", "process")
"""Where :class:`Monitor` identifies a closed event: in the :meth:`Monitor.step` at which it closes (deterministic:
the event is known at a fixed sample), or in a worker process (every step stays short; the event is reported by the
first step after the worker has finished it, or by :meth:`Monitor.finish`)."""
TRIM_CHUNK = 4096
"""Samples by which the buffers may outgrow what a next event can need before they are trimmed (at once)."""
"""What a :class:`MonitorEvent` reports: an event's detection, or its identification (when its window closed)."""


@dataclass(frozen=True)
class MonitorEvent:
    """One thing the monitor learnt at one sample.

    Attributes
    ----------
    kind : str
        ``"detection"`` (at once; ``event.link`` provisional) or ``"identification"`` (when the event's
        window closed: ``event`` is what :func:`identify_log` reports for it).
    sample : int
        Index of the sample (from the stream's first, 0) at which it became known.
    t : float
        That sample's time, s (the stream's clock).
    event : Event
        The stage's event, on the stream's clock and sample indices: for a detection ``event`` holds the
        samples seen so far [start, sample + 1); for an identification the event's [start, stop).
    """

    kind: str
    sample: int
    t: float
    event: Event

    @property
    def delay_samples(self) -> int:
        """Samples from the event's detection (its first sample) to when this became known."""
        assert self.event.event is not None
        return self.sample - self.event.event[0]

    @property
    def delay_s(self) -> float:
        """Time from the event's detection to when this became known, s."""
        assert self.event.t_detect is not None
        return self.t - self.event.t_detect

    def to_dict(self, planar: bool = True) -> dict[str, Any]:
        """JSON-friendly form (one line of ``impactid watch``)."""
        out: dict[str, Any] = {"kind": self.kind, "sample": self.sample, "t": self.t,
                               "delay_samples": self.delay_samples, "delay_s": self.delay_s}
        out.update(self.event.to_dict(planar=planar))
        out["event"] = None if self.event.event is None else list(self.event.event)
        return out


class Monitor:
    """Collision detection, isolation and identification, one sample at a time.

    Parameters
    ----------
    model : RobotModel
        The dynamics model the estimator and the stage know.
    estimator : Estimator
        Any estimator with a streaming ``update`` (reset here with ``model`` and ``dt``); not one that
        identifies with an offline smoother.
    dt : float
        The stream's sample period, s.
    thresholds : numpy.ndarray of shape (m,) or None
        Per-channel thresholds; None calibrates them on the first ``calibrate_s`` of the stream (assumed
        collision-free, as :func:`identify_log` does), and detection starts after it.
    calibrate_s : float
        Length of the calibration segment, s (without ``thresholds``).
    config : StageConfig or None
        The shared stage's settings.
    prior : Prior or None
        Planar arm: what is known of the contact.
    residual_std : numpy.ndarray of shape (m,) or None
        The residual's free-motion error level, for the planar events' uncertainty (by default the rms over
        the calibration segment, or none with explicit thresholds, as offline).
    warmup : bool
        Warm the estimator's kernels before the first sample (see :meth:`Estimator.warmup`).
    identify_in : str
        ``"step"``: a closed event is identified in the step at which it closes (that step takes the solver's
        time; the identification is known at a fixed sample).  ``"process"``: in a worker process started here
        (and answered once before the first sample), so that no step waits for the solver; the identification,
        the same event bit for bit, is reported by the first step after the worker has finished it, or by
        :meth:`finish`.  :meth:`close` (or leaving a ``with`` block) stops the worker.

    Notes
    -----
    :meth:`step` returns the :class:`MonitorEvent` s that became known at that sample: a detection
    ``need - 1`` samples after the event's first sample (``need = max(1, round(min_duration / dt))``), its
    identification ``quiet_need - 1`` samples after the event's end (``quiet_need = max(1,
    round(release_duration / dt))``), computed in that step (amortised: the stage's per-event cost is paid
    once, when the window closes).  See the module's docstring for what differs from ``identify_log``.
    """

    def __init__(self, model: RobotModel, estimator: Estimator, dt: float, *, thresholds: Any = None,
                 calibrate_s: float = 0.25, config: StageConfig | None = None, prior: Prior | None = None,
                 residual_std: Any = None, warmup: bool = True, identify_in: str = "step") -> None:
        if not isinstance(estimator, Estimator):
            raise TypeError(f"Monitor needs an impactid Estimator instance, got {type(estimator).__name__}")
        if type(estimator).identification_residual is not Estimator.identification_residual:
            raise ValueError(f"estimator {estimator.id!r} identifies with an offline smoother over the whole log, "
                             "which "
                             "a stream does not have; monitor with its causal parent instead")
        if type(estimator).detection_baseline is not Estimator.detection_baseline:
            raise ValueError(f"estimator {estimator.id!r} detects against adaptive thresholds (a moving baseline), "
                             "which the monitor does not reproduce yet; use identify_log on a recorded log")
        if estimator.output in ("joint_torque_and_energy", "multi_contact") or estimator.needs - {"q", "qd", "tau_m", "qdd", "base_wrench"}:
            raise ValueError(f"estimator {estimator.id!r} (output {estimator.output!r}, needs "
                             f"{', '.join(sorted(estimator.needs))}) is not supported by the monitor yet: it streams "
                             "q, qd, tau_m (and qdd) into single-contact residuals")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"the sample period must be a positive number of seconds, got {dt!r}")
        if identify_in not in IDENTIFY_IN:
            raise ValueError(f"identify_in must be one of {', '.join(IDENTIFY_IN)}, got {identify_in!r}")
        self.identify_in = identify_in
        self._pool: Any = None
        self.model = model
        self.estimator = estimator
        self.dt = float(dt)
        self.config = config or StageConfig()
        self.prior = prior or Prior()
        if not self.prior.empty and not model.planar:
            raise ValueError("priors (--prior-d, --prior-angle, --prior-normal) apply to the planar arm only")
        estimator.reset(model, self.dt)
        self.n_channels = estimator.n_outputs
        if thresholds is not None:
            if hasattr(thresholds, "along"):
                raise ValueError("a state-dependent threshold band is not supported by the monitor; give constant "
                                 "thresholds")
            thresholds = np.array(thresholds, dtype=float)
            if thresholds.shape != (self.n_channels,) or not np.all(np.isfinite(thresholds)) \
                    or not np.all(thresholds > 0):
                shown = thresholds.tolist() if thresholds.ndim == 1 else f"an array of shape {thresholds.shape}"
                raise ValueError(f"thresholds must be {self.n_channels} positive numbers, got {shown}")
            self.n_calibration = 0
        else:
            if not (isinstance(calibrate_s, (int, float)) and math.isfinite(calibrate_s) and calibrate_s > 0):
                raise ValueError(f"the threshold window must be a positive number of seconds, got {calibrate_s!r}")
            self.n_calibration = int(round(calibrate_s / self.dt))
            if self.n_calibration < 2:
                raise ValueError(f"the threshold window of {calibrate_s:g} s must cover at least 2 samples")
        self._given_thresholds = thresholds
        self._given_std = None if residual_std is None else np.array(residual_std, dtype=float)
        if self._given_std is not None and (self._given_std.shape != (self.n_channels,)
                                            or not np.all(np.isfinite(self._given_std)) or np.any(self._given_std < 0)):
            raise ValueError(f"residual_std must be {self.n_channels} non-negative numbers")
        detector = self.config.detector
        self.need = max(1, int(round(detector.min_duration / self.dt)))
        self.quiet_need = max(1, int(round(detector.release_duration / self.dt)))
        self.lag = int(round(max(estimator.residual_delay(), 0.0) / self.dt))
        self._warmup = warmup
        self._trim_at = self.lag + TRIM_CHUNK
        if identify_in == "process":
            self._start_worker()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> "Monitor":
        """Forget every sample and event: the next :meth:`step` is the stream's first."""
        self.estimator.reset(self.model, self.dt)
        if self._warmup:
            self.estimator.warmup()
        self.thresholds: np.ndarray | None = self._given_thresholds
        self.residual_std: np.ndarray | None = self._given_std
        self._set_levels()
        self.events: list[MonitorEvent] = []
        self.residual: np.ndarray | None = None
        self.n_samples = 0
        self.n_collisions = 0
        self._t: list[float] = []
        self._q: list[list[float]] = []
        self._r: list[list[float]] = []
        self._base = 0  # stream index of the buffers' first entry
        self._t01: tuple[float, float] | None = None  # the stream's first two times (its clock's period)
        self._last_t = -math.inf
        self._run_start = -1  # first sample of the current excursion above the thresholds (-1: none)
        self._active: int | None = None  # first sample of the open event
        self._quiet_start = -1  # first sample of the current quiet run in the open event (-1: none)
        self._finished = False
        for future in getattr(self, "_pending", []):  # a previous stream's identifications: not this one's
            future.cancel()
        self._pending: list[Any] = []  # identify_in="process": the events handed to the worker, oldest first
        return self

    def _start_worker(self) -> None:
        """Start the identification worker (one process, forked from this one where the platform allows, so
        that it starts with this process's imports and compiled kernels) and wait until it answers once: the
        first event does not pay for its start."""
        import multiprocessing
        import pickle
        from concurrent.futures import ProcessPoolExecutor

        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else None
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context(method))
        self._context = pickle.dumps((self.model, self.estimator.output, self.config, self.prior, self.lag))
        self._pool.submit(_context, self._context).result()

    def close(self) -> None:
        """Stop the identification worker (``identify_in="process"``); pending identifications are dropped
        (call :meth:`finish` first to collect them); the monitor identifies in the step afterwards."""
        if self._pool is not None:
            for future in self._pending:
                future.cancel()
            self._pending = []
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> "Monitor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _set_levels(self) -> None:
        if self.thresholds is None:
            self._thr: list[float] = []
            self._quiet: list[float] = []
            return
        self._thr = self.thresholds.tolist()
        self._quiet = (self.config.detector.release * self.thresholds).tolist()
        self._thr_min, self._quiet_min = min(self._thr), min(self._quiet)  # a shortcut for the channel loops

    @property
    def collisions(self) -> list[Event]:
        """The identified events so far (what :func:`identify_log` reports, in its ``collisions``)."""
        return [e.event for e in self.events if e.kind == "identification"]

    @property
    def planar(self) -> bool:
        return bool(self.model.planar)

    # ------------------------------------------------------------------ stepping
    def step(self, t: float, q: Any, qd: Any, tau_m: Any, qdd: Any = None,
             base_wrench: Any = None) -> list[MonitorEvent]:
        """Process one sample; return the events that became known at it (usually none).

        Parameters
        ----------
        t : float
            Time, s (increasing, one period ``dt`` after the previous sample).
        q, qd, tau_m : array-like of shape (n,)
            Joint positions (rad), velocities (rad/s) and motor torques (N m).
        qdd : array-like of shape (n,) or None
            Joint accelerations (rad/s^2), when measured.
        base_wrench : array-like of shape (3,) or (6,) or None
            Base force/torque reading, when the estimator uses one.

        Raises
        ------
        ValueError
            Time that does not increase, a stream already finished, or a non-finite input (the estimator
            names it; call :meth:`reset` to restart).
        """
        found = self._advance(t, q, qd, tau_m, qdd, base_wrench)
        if self._pending and self._pending[0].done():  # identify_in="process": what the worker finished
            ready = self._collect(self.n_samples - 1, self._last_t, wait=False)
            self.events.extend(ready)
            return found + ready
        return found

    def _advance(self, t: Any, q: Any, qd: Any, tau_m: Any, qdd: Any, base_wrench: Any) -> list[MonitorEvent]:
        t = float(t)
        if not t > self._last_t:
            raise ValueError(f"sample time {t!r} does not follow the previous one ({self._last_t!r})")
        if self._finished:
            raise ValueError("the stream was finished; call reset() to start another")
        q = np.asarray(q, dtype=float)
        if qdd is None and base_wrench is None:  # the common case: no Sample to build for a compiled step
            r = self.estimator.update_arrays(t, q, qd, tau_m)
        else:
            sample = Sample(t=t, q=q, qd=np.asarray(qd, dtype=float), tau_m=np.asarray(tau_m, dtype=float),
                            qdd=None if qdd is None else np.asarray(qdd, dtype=float),
                            base_wrench=None if base_wrench is None else np.asarray(base_wrench, dtype=float))
            r = self.estimator.update(sample)
        values = r.tolist()  # the buffers keep plain floats: copies (a caller may reuse its arrays), exact
        self._last_t = t
        k = self.n_samples
        self.n_samples = k + 1
        if k < 2:
            self._t01 = (t, t) if k == 0 else (self._t01[0], t)  # type: ignore[index]
        self._t.append(t)
        self._q.append(q.tolist())
        self._r.append(values)
        self.residual = r
        if self.thresholds is None:
            if self.n_samples == self.n_calibration:
                self._calibrate()
            return []
        if self._active is None:  # idle: does an excursion above the thresholds start or go on?
            if max(values) <= self._thr_min and -min(values) <= self._thr_min:
                above = False  # every channel within the lowest threshold (the common case, two C calls)
            else:
                above = any(x > h or -x > h for x, h in zip(values, self._thr))
            if not above:
                self._run_start = -1
                if k - self._base > self._trim_at:
                    self._trim(k)
                return []
            if self._run_start < 0:
                self._run_start = k
            if k - self._run_start + 1 < self.need:
                return []
            self._active = self._run_start
            self._quiet_start = -1
            out = [self._detection(k)]
        else:  # in an event: is every channel quiet, and for long enough?
            if not (max(values) <= self._quiet_min and -min(values) <= self._quiet_min):
                for x, low in zip(values, self._quiet):
                    if x > low or -x > low:
                        self._quiet_start = -1
                        return []
            if self._quiet_start < 0:
                self._quiet_start = k
            if k - self._quiet_start + 1 < self.quiet_need:
                return []
            out = []
            self._close(self._quiet_start, k, out)
        self.events.extend(out)
        return out

    def finish(self) -> list[MonitorEvent]:
        """End the stream: identify an open event as :func:`identify_log` does at a log's end (its samples
        run to the last one, or to a trailing quiet run however short); return what became known."""
        if self._finished:
            return []
        self._finished = True
        out: list[MonitorEvent] = []
        if self._active is not None:
            stop = self._quiet_start if self._quiet_start >= 0 else self.n_samples
            self._close(stop, self.n_samples - 1, out)
        out.extend(self._collect(self.n_samples - 1, self._last_t, wait=True))
        self.events.extend(out)
        return out

    # ------------------------------------------------------------------ internals
    def _calibrate(self) -> None:
        residual = np.array(self._r)
        self.thresholds = calibrate_thresholds(residual, self.config.detector)
        if self.residual_std is None:
            self.residual_std = np.sqrt(np.mean(residual ** 2, axis=0))
        self._set_levels()

    def _trim(self, k: int) -> None:
        """Drop buffered samples no future event can use (an event starting after ``k`` reads back ``lag``)."""
        drop = k + 1 - self.lag - self._base
        if drop > 0:
            del self._t[:drop], self._q[:drop], self._r[:drop]
            self._base += drop

    def _rows(self, start: int) -> tuple[int, list[float], list[list[float]], list[list[float]]]:
        """The buffered stream from ``start - lag`` (or the buffer's start) to the newest sample."""
        first = max(start - self.lag, 0)
        if first < self._base:
            raise RuntimeError("the monitor's buffer lost samples an event needs")  # a bug: _trim keeps them
        i = first - self._base
        return first, self._t[i:], self._q[i:], self._r[i:]

    def _detection(self, k: int) -> MonitorEvent:
        start = self._active
        assert start is not None and self.thresholds is not None
        n = self.model.n_joints
        i = start - self._base
        rows = np.array(self._r[i:i + self.need])
        thr = self.thresholds
        link = None
        if self.estimator.output != "scalar":
            ratio = np.abs(rows[:, :n]) / thr[:n]
            ordered = np.sort(ratio, axis=0)  # the median per joint (np.median's first call costs ~15 ms)
            half = self.need // 2
            middle = ordered[half] if self.need % 2 else 0.5 * (ordered[half - 1] + ordered[half])
            exceeded = np.flatnonzero(middle > 1.0)
            if exceeded.size == 0:
                exceeded = np.flatnonzero(ratio.max(axis=0) > 1.0)
            link = int(exceeded[-1]) + 1 if exceeded.size else 1
        event = Event(detected=True, t_detect=self._t[i], link=link, status="detected",
                      reason="detected; identification when the event's window closes",
                      force=None, d_c=None, d_c_on_link=None, thresholds=thr, event=(start, k + 1),
                      prior=self.prior.describe(), peak=float(np.abs(rows).max()))
        return MonitorEvent(kind="detection", sample=k, t=self._t[-1], event=event)

    def _close(self, stop: int, k: int, out: list[MonitorEvent]) -> None:
        """The open event ends at ``stop`` (known at sample ``k``): identify it in this step."""
        start = self._active
        assert start is not None and self.thresholds is not None and self._t01 is not None
        self.n_collisions += 1
        job = (start, stop, *self._rows(start), self._t01[1] - self._t01[0], self.n_collisions, k, self._t[-1])
        self._active = None
        self._run_start = -1
        self._quiet_start = -1
        if self._pool is None:
            out.append(self._identify(*job))
            return
        start, stop, first, t_list, q_list, r_list, period, count = job[:8]
        self._pending.append(self._pool.submit(_identify_remote, self._context, start, stop, first, t_list, q_list,
                                               r_list, period, count, self.thresholds, self.residual_std))

    def _collect(self, k: int, t_k: float, wait: bool) -> list[MonitorEvent]:
        """The worker's finished identifications, oldest first (all of them with ``wait``), as known at sample
        ``k`` (time ``t_k``)."""
        out = []
        while self._pending and (wait or self._pending[0].done()):
            event = self._pending.pop(0).result()
            out.append(MonitorEvent(kind="identification", sample=k, t=t_k, event=event))
        return out

    def _identify(self, start: int, stop: int, first: int, t_list: list[float], q_list: list[list[float]],
                  r_list: list[list[float]], period: float, count: int, k: int, t_k: float) -> MonitorEvent:
        """The offline stage's solver on the event's samples (stream indices ``first``...), in this step."""
        assert self.thresholds is not None
        event = _solve(self.model, self.estimator.output, self.config, self.prior, self.lag, start, stop, first, t_list,
                       q_list, r_list, period, count, self.thresholds, self.residual_std)
        return MonitorEvent(kind="identification", sample=k, t=t_k, event=event)


def _solve(model: RobotModel, output: str, config: StageConfig, prior: Prior, lag: int, start: int, stop: int,
           first: int, t_list: list[float], q_list: list[list[float]], r_list: list[list[float]], period: float,
           count: int, thresholds: np.ndarray, residual_std: np.ndarray | None) -> Event:
    """The event [start, stop) identified from the buffered samples that start at stream index ``first``, with one
    sample extrapolated after the last, as the offline stage's clock extrapolates past a log's end; on the stream's
    indices."""
    t = np.array(t_list + [t_list[-1] + period])
    q = np.array(q_list + [q_list[-1]])
    r = np.array(r_list + [r_list[-1]])
    found = Detection(start=start - first, stop=stop - first)
    event = _one(found, r, q, model, t, thresholds, output, config, prior, lag, None, residual_std)
    return _shifted(event, first, count)


@functools.lru_cache(maxsize=2)
def _context(blob: bytes) -> tuple[Any, ...]:
    """The worker's (model, output kind, stage config, prior, lag), unpickled once per monitor."""
    import pickle

    return tuple(pickle.loads(blob))


def _identify_remote(blob: bytes, *job: Any) -> Event:
    """:func:`_solve` in the worker process, its context (model, output kind, stage config, prior, lag) from
    ``blob``: the same solver on the same samples, the same event."""
    return _solve(*_context(blob), *job)


def _shifted(event: Event, offset: int, count: int) -> Event:
    """``event`` (indices on a buffered slice that starts at stream sample ``offset``) on the stream's indices."""
    def move(pair: tuple[int, int] | None) -> tuple[int, int] | None:
        return None if pair is None else (pair[0] + offset, pair[1] + offset)

    return replace(event, event=move(event.event), window=move(event.window), n_events=count,
                   point_sample=None if event.point_sample is None else event.point_sample + offset)


__all__ = ["KINDS", "Monitor", "MonitorEvent"]
