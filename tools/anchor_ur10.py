"""The UR10 anchor: what the two real UR10 logs say about the robot's friction, drives, sensors and clock.

Prints (and with ``--json`` writes) the figures the ``ur10`` realistic plant preset carries
(:mod:`impactid.plant.presets`), each with its standard error:

* **friction and reflected rotor inertia per joint** from ``no_torque.csv`` (5.7 s of collision-free
  motion): least squares of the nominal model's one-step momentum balance, summed over 50 ms windows
  (no acceleration is differentiated twice), on Coulomb (tanh, 0.01 rad/s), viscous, armature (q̈) and
  a constant offset per joint;
* **current noise** per joint: the white part of the measured currents (second differences over
  sqrt 6) at rest (``ur-static.csv``) and in motion (``no_torque.csv``, the samples faster than
  0.2 rad/s);
* **the clock**: the logging steps and how often each occurs;
* **resolution**: the smallest step of q, q̇ and the currents in each log.

Usage: ``python tools/anchor_ur10.py [DATA_DIR] [--json OUT]`` (default: ``tests/data/ur10-ext_observer``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WINDOW = 5
"""Samples per summing window (50 ms at 100 Hz)."""


def _open(path: Path):
    from impactid import api

    return api.open_log(path, robot="ur10", columns="ur10_ext_observer")


def friction_and_armature(path: Path) -> dict[str, list[float]]:
    """Coulomb, viscous, armature and offset per joint (with standard errors) from a collision-free log."""
    run = _open(path)
    log, model = run.log, run.model
    dt = log.dt
    q, qd, tau = log.q, log.qd, log.tau_m
    qdd = np.diff(qd, axis=0) / dt
    # one-step balance: ID(q[k], qd[k], qdd[k]) - tau[k] = -(friction + armature qdd + offset)  (no contact)
    lhs = model.inverse_dynamics(q[:-1], qd[:-1], qdd) - tau[:-1]
    out: dict[str, list[float]] = {k: [] for k in ("coulomb", "viscous", "armature", "offset", "coulomb_se",
                                                   "viscous_se", "armature_se", "offset_se")}
    m = (lhs.shape[0] // WINDOW) * WINDOW
    for j in range(log.n_joints):
        v = qd[:-1, j]
        feats = np.column_stack([np.tanh(v / 0.01), v, qdd[:, j], np.ones_like(v)])
        a = -feats[:m].reshape(-1, WINDOW, 4).sum(axis=1)
        b = lhs[:m, j].reshape(-1, WINDOW).sum(axis=1)
        coef, *_ = np.linalg.lstsq(a, b, rcond=None)
        resid = b - a @ coef
        dof = max(len(b) - 4, 1)
        cov = np.linalg.inv(a.T @ a) * (resid @ resid) / dof
        se = np.sqrt(np.diag(cov))
        for key, value, err in zip(("coulomb", "viscous", "armature", "offset"), coef, se):
            out[key].append(float(value))
            out[key + "_se"].append(float(err))
    return out


def current_noise(path: Path, min_speed: float | None = None) -> list[float]:
    """White current noise per joint (A): second differences / sqrt 6, over the samples faster than
    ``min_speed`` rad/s (all samples when None)."""
    raw = np.loadtxt(path, delimiter=",")
    current, qd = raw[:, 13:19], raw[:, 7:13]
    dd = np.diff(current, 2, axis=0)
    noise = []
    for j in range(6):
        keep = np.ones(len(dd), dtype=bool) if min_speed is None else np.abs(qd[1:-1, j]) > min_speed
        noise.append(float(np.std(dd[keep, j]) / np.sqrt(6)) if keep.sum() > 10 else float("nan"))
    return noise


def clock(path: Path) -> dict[str, list[float]]:
    """Logging steps (s, rounded to 0.1 ms) and their shares."""
    t = np.loadtxt(path, delimiter=",", usecols=0)
    steps, counts = np.unique(np.round(np.diff(t), 4), return_counts=True)
    return {"steps_s": steps.tolist(), "shares": (counts / counts.sum()).round(4).tolist()}


def resolution(path: Path) -> dict[str, float]:
    """Smallest nonzero step of q (rad), q̇ (rad/s) and the currents (A) in a log."""
    raw = np.loadtxt(path, delimiter=",")
    out = {}
    for name, cols in (("q", slice(1, 7)), ("qd", slice(7, 13)), ("current", slice(13, 19))):
        d = np.abs(np.diff(raw[:, cols], axis=0))
        out[name] = float(d[d > 0].min())
    return out


def main(argv: list[str]) -> int:
    args = [a for a in argv if not a.startswith("--")]
    data = Path(args[0]) if args else ROOT / "tests" / "data" / "ur10-ext_observer"
    doc = {
        "source": str(data),
        "friction_and_armature": friction_and_armature(data / "no_torque.csv"),
        "current_noise_at_rest_a": current_noise(data / "ur-static.csv"),
        "current_noise_in_motion_a": current_noise(data / "no_torque.csv", min_speed=0.2),
        "clock": clock(data / "no_torque.csv"),
        "clock_static": clock(data / "ur-static.csv"),
        "resolution_motion_log": resolution(data / "no_torque.csv"),
        "resolution_static_log": resolution(data / "ur-static.csv"),
    }
    fa = doc["friction_and_armature"]
    for key in ("coulomb", "viscous", "armature", "offset"):
        print(f"{key:>9}: " + " / ".join(f"{v:.3g} ± {e:.2g}" for v, e in zip(fa[key], fa[key + "_se"])))
    print("current noise at rest [A]: " + " / ".join(f"{x:.4f}" for x in doc["current_noise_at_rest_a"]))
    print("current noise in motion [A]: " + " / ".join(f"{x:.4f}" for x in doc["current_noise_in_motion_a"]))
    print(f"clock (motion log): steps {doc['clock']['steps_s']} s, shares {doc['clock']['shares']}")
    print(f"resolution (static log): {doc['resolution_static_log']}")
    if "--json" in argv:
        out = Path(argv[argv.index("--json") + 1])
        out.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
