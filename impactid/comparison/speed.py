"""Cost of every estimator and of 3-D localization (benchmark figures, not tests).

``update_p50_us`` / ``update_p99_us`` / ``update_us`` are the median, 99th percentile and mean of one
streaming update (the control-rate path), after :meth:`~impactid.estimators.base.Estimator.warmup`,
with Python's garbage collector paused as a control loop would run, from the repeat whose p99 is
lowest (the one least disturbed by the rest of the machine);
``batch_us_per_sample`` is the cost of ``run`` divided by the number of samples.  For ``direct`` and
``momentum``, ``reference_us_per_sample`` is a bare vectorized implementation of the same maths on the
same model, the yardstick for the batch path.  Batch figures are the best of ``repeats`` timings.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
from scipy import signal

from impactid.estimators import make
from impactid.io.log import Log


def speed_log(duration: float = 10.0, dt: float = 1e-3, robot: str = "planar3") -> Log:
    """A collision-free log of back-and-forth trapezoidal moves (ideal sensors), seeded."""
    from impactid.plant import Move, Scenario, TrapezoidalTrajectory, free_scenario, simulate
    from impactid.robots import get_robot

    spec = get_robot(robot)
    if spec.planar:
        moves = (
            Move(goal=(0.8, 0.6, 0.5), duration=2.0, dwell=0.5),
            Move(goal=(0.1, 1.6, -0.8), duration=2.0, dwell=0.5),
            Move(goal=(0.6, 1.0, 0.9), duration=2.0, dwell=0.5),
            Move(goal=(0.2, 1.2, -0.4), duration=1.5, dwell=0.5),
        )
        traj = TrapezoidalTrajectory(start=(0.2, 1.2, -0.4), moves=moves, delay=0.5)
        scenario = Scenario(trajectory=traj, duration=duration, dt=dt, name="speed")
    else:
        scenario = free_scenario(np.random.default_rng(0), duration=duration, robot=spec, name="speed")
    return simulate(scenario, np.random.default_rng(0))


def _best(fn: Callable[[], object], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def reference_direct(model: Any, log: Log) -> np.ndarray:
    """Bare Eq. (3): M q_ddot + C q_dot + g - tau_m, vectorized."""
    assert log.qdd is not None
    return model.inverse_dynamics(log.q, log.qd, log.qdd) - log.tau_m


def reference_momentum(model: Any, log: Log, gain: float = 100.0) -> np.ndarray:
    """Bare momentum observer (semi-implicit increments, exact first-order filter), vectorized."""
    dt = log.dt
    dy = np.zeros(log.q.shape)
    dy[1:] = dt * (model.inverse_dynamics(log.q[:-1], log.qd[:-1], np.diff(log.qd, axis=0) / dt) - log.tau_m[:-1])
    a = np.exp(-gain * dt)
    return signal.lfilter([(1 - a) / dt], [1.0, -a], dy, axis=0)


def measure_speed(
    specs: list[tuple[str, str, dict[str, Any]]], repeats: int = 3, stream_samples: int = 3000, robot: str = "planar3",
    duration: float = 10.0, time_limit_s: float = 120.0,
) -> dict[str, dict[str, float]]:
    """Timing figures per estimator (see the module docstring).

    Parameters
    ----------
    specs : list of (label, id, params)
        Estimators to time: a label for the results, an id or ``module:Class``, hyperparameters.
    repeats : int
        Timings per batch figure; the best is kept.
    stream_samples : int
        Samples of the log fed to the streaming ``update`` per repeat (each update timed on its own).
    robot : str
        The robot (its exact model is the estimators' model).
    duration : float
        Length of the timing log, s.
    time_limit_s : float
        An estimator whose timing takes longer is left out.
    """
    from impactid.comparison.runner import _deadline, _Timeout

    from impactid.model import nominal_model

    log = speed_log(duration=duration, robot=robot)
    model = nominal_model(robot, "exact")
    samples = [log.sample(k) for k in range(min(stream_samples, log.n_samples))]
    results: dict[str, dict[str, float]] = {}
    for label, name, params in specs:
        try:
            with _deadline(time_limit_s):
                row = _time_one(make(name, **params).reset(model, log.dt), model, log, samples, repeats)
        except (Exception, SystemExit, _Timeout):  # noqa: BLE001 - an estimator that cannot be timed is left out
            continue
        reference = {"direct": reference_direct, "momentum": reference_momentum}.get(name) if not params else None
        if reference is not None:
            row["reference_us_per_sample"] = 1e6 * _best(lambda: reference(model, log), repeats) / log.n_samples
        results[label] = row
    return results


def _time_one(est: Any, model: Any, log: Log, samples: list[Any], repeats: int) -> dict[str, float]:
    import gc

    est.run(log)  # warm-up (compilation, caches)
    times = np.empty((repeats, len(samples)))
    clock = time.perf_counter
    gc_was = gc.isenabled()
    gc.disable()  # a control loop runs without the collector's pauses; time it the same way
    try:
        for rep in range(repeats):
            est.reset(model, log.dt)
            est.warmup()
            for i, s in enumerate(samples):
                t0 = clock()
                est.update(s)
                times[rep, i] = clock() - t0
    finally:
        if gc_was:
            gc.enable()
    best = int(np.argmin(np.percentile(times, 99, axis=1)))  # the repeat least disturbed by the machine
    return {
        "update_us": 1e6 * float(times[best].mean()),
        "update_p50_us": 1e6 * float(np.percentile(times[best], 50)),
        "update_p99_us": 1e6 * float(np.percentile(times[best], 99)),
        "batch_us_per_sample": 1e6 * _best(lambda: est.run(log), repeats) / log.n_samples,
        "n_samples": float(log.n_samples),
    }


def measure_compiled_steps(robot: str = "planar3", repeats: int = 3, duration: float = 2.0) -> dict[str, Any]:
    """Cost of each compiled streaming step inside a compiled loop over a log (no Python call per sample): the
    arithmetic a control loop written in compiled code pays per step, the figure a C++ observer's per-step time
    compares with.  ``update_p50_us`` of :func:`measure_speed` is this plus the cost of calling from Python (numba's
    dispatch of the step's arrays, the fresh residual array, the estimator's method).

    Returns ``{estimator: {"step_ns": best mean ns per step over repeats, "n_samples": ...}}`` for momentum, kalman
    and direct, the estimators with a compiled step (one left out when it has none on this robot's model).
    """
    from numba import njit

    from impactid.model import nominal_model

    @njit
    def loop5(step: Any, state: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray) -> int:
        bad = 0
        for k in range(1, q.shape[0]):
            bad += step(state, q[k], qd[k], tau[k], out) != 0
        return bad

    @njit
    def loop6(step: Any, state: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray,
              none: np.ndarray) -> int:
        bad = 0
        for k in range(1, q.shape[0]):
            bad += step(state, q[k], qd[k], none, tau[k], out) != 0
        return bad

    log = speed_log(duration=duration, robot=robot)
    model = nominal_model(robot, "exact")
    q, qd, tau = (np.ascontiguousarray(a, dtype=float) for a in (log.q, log.qd, log.tau_m))
    results: dict[str, Any] = {}
    for name in ("momentum", "kalman", "direct"):
        best = math.inf
        for rep in range(repeats + 1):  # the first also compiles the loop: not counted
            est = make(name).reset(model, log.dt)
            est.update(log.sample(0))  # loads the step and starts it (Kalman's first sample takes Python)
            step = getattr(est, "_direct_step" if name == "direct" else "_step", None)
            if step is None:
                break
            state = est._step_state.copy()  # noqa: SLF001
            out = np.zeros(model.n_joints)
            t0 = time.perf_counter()
            bad = (loop6(step, state, q, qd, tau, out, np.zeros(0)) if name == "direct"
                   else loop5(step, state, q, qd, tau, out))
            elapsed = time.perf_counter() - t0
            if bad:
                raise RuntimeError(f"{name}: the compiled step refused {bad} samples of the timing log")
            if rep:
                best = min(best, elapsed)
        if math.isfinite(best):
            results[name] = {"step_ns": 1e9 * best / (log.n_samples - 1), "n_samples": float(log.n_samples - 1)}
    return results


def measure_monitor(robot: str, estimator: str = "momentum", repeats: int = 3, seed: int = 0,
                    sensors: str = "realistic") -> dict[str, Any]:
    """Cost of :meth:`impactid.identification.monitor.Monitor.step` per sample, as a user calling it pays (the
    arrays of one sample in, the events out), on a simulated impact (``sensors`` noise, thresholds calibrated on the
    stream's first 0.25 s as the monitor does), with the garbage collector paused, from the repeat whose p99 is
    lowest.

    ``step_p50_us`` / ``step_p99_us`` / ``step_max_us`` cover every step after the calibration segment except those
    that identify a closed event (detection and isolation: the estimator's update, the thresholds, the detection
    with its provisional link); ``identify_step_ms`` is the slowest step that identified an event (the stage's
    solver, once per event), the least over the repeats (the first event of a process also pays for lazy imports
    and compilation); ``detections`` / ``identifications`` what the stream produced.
    """
    import gc

    from impactid.identification.monitor import Monitor
    from impactid.model import nominal_model
    from impactid.plant import random_scenario, simulate
    from impactid.robots import get_robot

    spec = get_robot(robot)
    model = nominal_model(spec, "exact")
    rng = [np.random.default_rng(s) for s in np.random.SeedSequence([seed, 25]).spawn(2)]
    log = simulate(random_scenario(rng[0], link=min(3, spec.n_joints), robot=spec, sensors=sensors,
                                   force_range=(100.0, 200.0)), rng[1])
    mon = Monitor(model, make(estimator), log.dt)
    rows = [(float(log.t[k]), log.q[k], log.qd[k], log.tau_m[k]) for k in range(log.n_samples)]
    clock = time.perf_counter
    best: dict[str, Any] | None = None
    identify: list[float] = []
    gc_was = gc.isenabled()
    for _ in range(repeats):
        mon.reset()
        times = np.empty(len(rows))
        kinds: list[str] = [""] * len(rows)
        gc.disable()
        try:
            for k, (t, q, qd, tau) in enumerate(rows):
                t0 = clock()
                events = mon.step(t, q, qd, tau)
                times[k] = clock() - t0
                if events:
                    kinds[k] = events[-1].kind
        finally:
            if gc_was:
                gc.enable()
        plain = np.array([k >= mon.n_calibration and kinds[k] != "identification" for k in range(len(rows))])
        ident = [times[k] for k in range(len(rows)) if kinds[k] == "identification"]
        row = {"step_p50_us": 1e6 * float(np.percentile(times[plain], 50)),
               "step_p99_us": 1e6 * float(np.percentile(times[plain], 99)),
               "step_max_us": 1e6 * float(times[plain].max()),
               "identify_step_ms": 1e3 * float(max(ident)) if ident else None,
               "detections": kinds.count("detection"), "identifications": len(ident),
               "n_steps": int(plain.sum()), "estimator": estimator}
        if ident:
            identify.append(1e3 * float(max(ident)))
        if best is None or row["step_p99_us"] < best["step_p99_us"]:
            best = row
    assert best is not None
    best["identify_step_ms"] = min(identify) if identify else None
    return best


def measure_localization(robot: str, repeats: int = 3, seed: int = 0) -> dict[str, Any]:
    """Cost of 3-D localization on one simulated impact of ``robot``: the line of action per event (a
    link-7/6 contact: the wrench's lines, their crossings with the surfaces and the 3-D fit of each crossing over
    the window), one contact-particle-filter tick, a whole CPF event (the window scan, the filter, the fits and
    the judgement), and a whole event of the stage (``locate_event_ms``)."""
    from impactid.estimators import make
    from impactid.identification import identify_log, spatial
    from impactid.model import nominal_model
    from impactid.plant import random_scenario, simulate
    from impactid.robots import get_robot

    spec = get_robot(robot)
    model = nominal_model(spec, "exact")
    config = spatial.SpatialConfig()
    n = spec.n_joints
    out: dict[str, Any] = {"particles": config.particles, "line_of_action_ms": None, "cpf_event_ms": None,
                           "cpf_tick_ms": None, "notes": []}
    if n < 6:
        out["notes"].append(f"no line of action: it needs a link with 6 joints upstream, {spec.name} has {n}")
    surfaces = spatial.link_surfaces(model)
    for link, key in ((n, "line_of_action_ms"), (min(n, max(2, n - 2)), "cpf_event_ms")):
        if key == "line_of_action_ms" and n < 6:
            continue
        if surfaces[link - 1] is None:
            out["notes"].append(f"no {key[:-3].replace('_', ' ')} timing: link {link} has no collision surface")
            continue
        rng = [np.random.default_rng(s) for s in np.random.SeedSequence([seed, link]).spawn(2)]
        log = simulate(random_scenario(rng[0], link=link, robot=spec, force_range=(100.0, 200.0)), rng[1])
        res = identify_log(log, make("direct"), model)
        event = res.first
        if event.window is None:
            out["notes"].append(f"no {key[:-3].replace('_', ' ')} timing: the impact on link {link} was not detected")
            continue
        rows = np.arange(*event.window)
        q_rows, tau_rows = log.q[rows], res.residual[rows]
        k = event.link or link
        level = np.sqrt(np.mean(res.residual[:250] ** 2, axis=0))[:n]
        if key == "line_of_action_ms":
            def loa() -> None:
                win = spatial.prepare(model, q_rows, tau_rows, None, res.thresholds[:n], config, level)
                seeds, _ = spatial.line_of_action_seeds(win, max(k, 6))
                spatial._fits(win, seeds)  # noqa: SLF001

            loa()
            out[key] = 1e3 * _best(loa, repeats)
            out["locate_event_ms"] = 1e3 * _best(lambda: spatial.identify(model, k, q_rows, tau_rows, None,
                                                                          res.thresholds[:n], config, level), repeats)
        else:
            out[key] = 1e3 * _best(lambda: spatial.contact_particle_filter(model, k, q_rows, tau_rows,
                                                                            res.thresholds[:n], config, level=level),
                                   repeats)
            out["cpf_tick_ms"] = _cpf_tick(model, k, q_rows, tau_rows, res.thresholds[:n], config, repeats)
    return out


def _cpf_tick(model: Any, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, scale: np.ndarray, config: Any,
              repeats: int) -> float:
    """One tick of the particle filter (move, score every particle, reweight) with config.particles particles, ms."""
    from impactid.identification import spatial

    surfaces = spatial.link_surfaces(model)
    links = [k for k in range(link, model.n_joints + 1) if surfaces[k - 1] is not None]
    cands = [spatial._candidates(model.urdf, k, config.candidates_per_link) for k in links]  # noqa: SLF001
    rng = np.random.default_rng(0)
    which = rng.integers(0, len(links), config.particles)
    index = np.array([rng.integers(0, len(cands[s].points)) for s in which])
    weights = 1.0 / (config.sigma * np.maximum(scale, 1e-9))
    logw = np.zeros(config.particles)
    q, tau = q_rows[len(q_rows) // 2], tau_rows[len(tau_rows) // 2]
    # the filter computes its links' kinematics once per window (with the fit's); a tick reuses them
    poses = {k: (*model.link_pose(q, k), model.frame_jacobian(q, k)) for k in links}

    def tick() -> None:
        nonlocal logw
        move = rng.random(config.particles) < config.motion_probability
        neighbours = np.array([cands[s].neighbours[i] for s, i in zip(which[move], index[move])])
        if neighbours.size:
            index[move] = neighbours[np.arange(len(neighbours)), rng.integers(1, neighbours.shape[1], len(neighbours))]
        res, _ = spatial._score_particles(model, q, tau, links, cands, index, which, weights, config.mu, None,  # noqa: SLF001
                                          poses)
        logw = logw - 0.5 * res**2
        w = np.exp(logw - logw.max())
        w /= w.sum()

    tick()
    return 1e3 * _best(tick, max(repeats, 5) * 20)
