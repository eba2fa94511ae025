"""Does the simulated robot describe the real one?  The residual floor of the plant against a real robot's.

The realistic presets of the UR10 and the Panda are anchored to real logs (:mod:`impactid.plant.presets`);
every benchmark of those robots checks the anchor again, with the nominal model and the momentum observer
on both sides, and reports the floors side by side (p95 of |r| per joint) with their ratio:

* **ur10**: the plant driven along the real ``no_torque.csv`` joint trajectory (shipped with impactid,
  MIT), sampled by the UR10's clock; both logs read the way real logs are (resampled onto 10 ms), floors on
  the second half (as ``impactid replay`` takes them), also with joint friction fitted on the first half;
* **panda**: the plant on a 10 s exciting trajectory, floors over 0.5-10 s, against those measured on a
  real Panda exciting trajectory (the data of Gaz et al., RA-L 2019, GPL-3, not redistributed here:
  ``tools/anchor_panda.py`` reproduces the figures from it).
"""

from __future__ import annotations

from importlib import resources
from typing import Any

import numpy as np

RATIO_BAND = (0.5, 2.0)
"""The simulated floor must lie within this factor of the real one on every joint."""
PANDA_REAL_FLOOR_P95 = (2.46, 6.29, 4.50, 5.25, 1.02, 1.00, 0.32)
"""N m: momentum observer (K = 100 /s), example-robot-data's Panda model, on the first 10 s (from 0.5 s) of a
real Panda exciting trajectory at 1 kHz (Gaz et al.'s repository FrankaEmikaPandaDynModel,
matlab/data/Exciting_Traj/Trajectory_1), resampled by impactid; ``tools/anchor_panda.py``."""
PANDA_REAL_SOURCE = ("a real Panda exciting trajectory (1 kHz, joint-torque sensors; the data of Gaz et al., RA-L "
                     "2019, GPL-3, not redistributed: tools/anchor_panda.py reproduces the figures)")
TRACE_STEP = 1
"""Every how many samples the stored traces keep (figures)."""


def _floor(model: Any, log: Any, start: int, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    from impactid.estimators import make

    r = make("momentum").reset(model, log.dt).run(log.readonly())
    return np.percentile(np.abs(r[start:stop]), 95, axis=0), r


def _friction_fitted(model: Any, log: Any) -> Any:
    from impactid.calibration import CalibrationError, calibrate

    try:
        return calibrate([log.slice(0, log.n_samples // 2)], model, window_s=0.05, fit="friction").model
    except CalibrationError:
        return None


def ur10_anchor(seed: int = 0) -> dict[str, Any]:
    """The UR10's anchor: the real log and the plant along its trajectory (see the module docstring)."""
    from impactid.io.bags import load_foreign
    from impactid.model import nominal_model
    from impactid.plant import simulate
    from impactid.plant.scenario import Scenario, sensor_preset
    from impactid.plant.trajectory import RecordedTrajectory
    from impactid.robots import get_robot

    spec = get_robot("ur10")
    model = nominal_model(spec)
    with resources.as_file(resources.files("impactid.robots").joinpath("anchors", "ur10_no_torque.csv")) as path:
        real = load_foreign(path, columns="ur10_ext_observer", robot="ur10").resampled()
    preset = sensor_preset("realistic", spec)
    trajectory = RecordedTrajectory(t=tuple(real.t.tolist()), q=tuple(map(tuple, real.q.tolist())))
    scenario = Scenario(trajectory=trajectory, robot=spec, sensors=preset.sensors, friction=preset.friction,
                        link_friction=preset.link_friction, armature=preset.armature,
                        plant_without=preset.plant_without, duration=trajectory.end_time, name="ur10-anchor")
    sim = simulate(scenario, np.random.default_rng(seed)).resampled()
    out: dict[str, Any] = {"robot": "ur10", "source": "no_torque.csv (real UR10, ext_observer, MIT)",
                           "what": "momentum observer, nominal model, p95 of |r| on the second half",
                           "ratio_band": list(RATIO_BAND)}
    for name, log in (("real", real), ("simulated", sim)):
        half = log.n_samples // 2
        floor, r = _floor(model, log, half)
        fitted = _friction_fitted(model, log)
        out[name] = {"floor_p95_nm": floor.tolist(), "duration_s": float(log.t[-1] - log.t[0]),
                     "friction_fitted_floor_p95_nm": None if fitted is None else _floor(fitted, log, half)[0].tolist(),
                     "t": (log.t[::TRACE_STEP] - log.t[0]).round(4).tolist(), "residual": r[::TRACE_STEP].round(4).tolist()}
    out["ratio"] = (np.asarray(out["simulated"]["floor_p95_nm"]) / np.asarray(out["real"]["floor_p95_nm"])).tolist()
    out["within_band"] = bool(all(RATIO_BAND[0] <= x <= RATIO_BAND[1] for x in out["ratio"]))
    return out


def panda_anchor(seed: int = 0) -> dict[str, Any]:
    """The Panda's anchor: the plant on an exciting trajectory against the real figures."""
    from impactid.model import nominal_model
    from impactid.plant import excitation_scenario, simulate
    from impactid.robots import get_robot

    spec = get_robot("panda")
    model = nominal_model(spec)
    rng = np.random.default_rng(seed)
    scenario = excitation_scenario(rng, sensors="realistic", robot=spec)
    sim = simulate(scenario, np.random.default_rng(seed + 1)).resampled()
    t = sim.t - sim.t[0]
    start, stop = int(np.searchsorted(t, 0.5)), int(np.searchsorted(t, 10.0))
    floor, r = _floor(model, sim, start, stop)
    ratio = floor / np.asarray(PANDA_REAL_FLOOR_P95)
    return {"robot": "panda", "source": PANDA_REAL_SOURCE,
            "what": "momentum observer, nominal model (example-robot-data's URDF), p95 of |r| over 0.5-10 s",
            "ratio_band": list(RATIO_BAND), "real": {"floor_p95_nm": list(PANDA_REAL_FLOOR_P95)},
            "simulated": {"floor_p95_nm": floor.tolist(), "trajectory": "impactid's 10 s exciting trajectory",
                          "t": t[::10].round(4).tolist(), "residual": r[::10].round(4).tolist()},
            "ratio": ratio.tolist(), "within_band": bool(np.all((ratio >= RATIO_BAND[0]) & (ratio <= RATIO_BAND[1])))}


ANCHORS = {"ur10": ur10_anchor, "panda": panda_anchor}
"""The robots with a real anchor, and how each is checked."""


def anchors_for(sets: Any, seed: int = 0) -> dict[str, Any]:
    """The anchor of every robot that a realistic set of ``sets`` runs (empty for the others)."""
    robots = dict.fromkeys(s.robot for s in sets if s.sensors == "realistic" and s.robot in ANCHORS)
    return {robot: ANCHORS[robot](seed) for robot in robots}


__all__ = ["ANCHORS", "PANDA_REAL_FLOOR_P95", "RATIO_BAND", "anchors_for", "panda_anchor", "ur10_anchor"]
