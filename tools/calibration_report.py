"""The calibration figures the README quotes: ``reports/calibration/calibration.json`` and ``calibration.md``.

* **The real UR10** (``no_torque.csv``, MIT): ``impactid calibrate --holdout 0.5`` (first half fitted, second half
  held out), against the nominal model and the friction-only fit like for like (the same command with ``--fit
  friction``; the figure of ``reports/real-ur10/replay.json`` beside it); the held-out half split into moving and
  standstill samples; the posterior intervals of the friction and rotor inertia.
* **The simulated realistic plants** of every robot: 10 s of ``impactid excite`` motion (its design at the
  command's default budget), calibrated with ``--fit auto``; held out: a 10 s collision-free point-to-point run of
  the same plant (other seeds).  Per joint the model error (0.2 s window-mean rms, the run's constant sensor
  bias removed: no model can know it) and the momentum observer's p95, nominal against calibrated; the fit's
  time; how many of the plant's friction and rotor-inertia coefficients lie within their 95 % intervals, and the
  intervals' coverage over :data:`REALIZATIONS` realizations of the plant and its sensors.
* **The real Panda** (optional, ``--panda DIR``: Gaz et al.'s exciting trajectory, GPL-3, read locally and never
  copied): the raw log as recorded, ``--fit auto`` on its first 10 s, held-out floors on the rest against the
  published identified model (the URDF's link inertias without the hand, the paper's sigmoid friction) in the
  same observer; the published model's floors on the fitted 10 s and as issue 26 quotes them; the velocity noise's
  share of the floor.

Usage: ``python tools/calibration_report.py [--panda DIR] [--out reports/calibration]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("planar3", "panda", "iiwa", "ur5", "ur10")
SEEDS = {"excitation": (0, 1), "held_out": (2, 3)}
REALIZATIONS = 5
"""Realizations of each simulated plant (the first is the headline one) over which the coverage of the 95 %
intervals is counted."""
NOISE_CUTOFF_HZ = 20.0
"""The real Panda: the velocity-noise share of the floor is what q_dot's content above this puts into r (the exciting
trajectory's velocity has 99.9 % of its power below 0.5 Hz; the log's velocity noise is white to ~32 Hz and beyond)."""
ISSUE_PUBLISHED_P95 = [1.57, 3.92, 1.66, 1.99, 0.27, 0.26, 0.10]
"""N m: the published model's floors as issue 26 quotes them ("momentum observer, impactid's gain, on the held-out
seconds"); not reproduced here under any condition tried (see the report)."""


def _intervals(result, names):
    out = {}
    for name in names:
        if name in result.names:
            lo, hi = result.interval(name)
            out[name] = {"value": float(result.values[result.names.index(name)]), "interval95": [lo, hi]}
    return out


STANDSTILL_RAD_S = 1e-3
"""rad/s: a joint whose |q_dot| is below this stands still (the real UR10's log writes velocities to 1e-4 rad/s)."""


def _standstill_split(models: dict, log, start: int) -> dict:
    """Per model, the momentum observer's |r| on the held-out samples from ``start`` (the observer run over the
    whole log, as :func:`impactid.calibration.validate.validate` does), split per joint into moving samples and
    standstill ones (|q_dot| < :data:`STANDSTILL_RAD_S`): at standstill a joint's friction is static -- it takes
    whatever value in [-F_s, F_s] holds the joint -- so no friction that is a function of the velocity (any
    form here, friction-only or calibrated) predicts it, and |r| there is the held torque itself."""
    from impactid.calibration.validate import GAIN
    from impactid.estimators import make

    n = log.n_joints
    still = np.abs(log.qd[start:]) < STANDSTILL_RAD_S
    tau = log.tau_m[start:]
    share = still.mean(axis=0)
    # the p95 over all held-out samples is at least the (1 - 0.05 / share) quantile of |r| over the standstill ones
    level = [1.0 - 0.05 / x if x > 0.05 else None for x in share]

    def bound(values: np.ndarray, j: int) -> float | None:
        return None if level[j] is None else float(np.quantile(np.abs(values[still[:, j], j]), level[j]))

    out = {"standstill_share": share.tolist(),
           "p95_bound_zero_at_standstill_nm": [bound(tau, j) for j in range(n)],
           "standstill_abs_torque_mean_nm": [float(np.abs(tau[still[:, j], j]).mean()) if still[:, j].any() else None
                                             for j in range(n)],
           "standstill_torque_range_nm": [[float(tau[still[:, j], j].min()), float(tau[still[:, j], j].max())]
                                          if still[:, j].any() else None for j in range(n)]}
    for name, model in models.items():
        r = np.abs(make("momentum", gain=GAIN).reset(model, log.dt).run(log.readonly())[start:, :n])
        out[name] = {"moving_p95_nm": [float(np.percentile(r[~still[:, j], j], 95)) for j in range(n)],
                     "standstill_mean_nm": [float(r[still[:, j], j].mean()) if still[:, j].any() else None
                                            for j in range(n)],
                     "p95_bound_from_standstill_nm": [bound(r, j) for j in range(n)],
                     "rms_nm": np.sqrt(np.mean(r**2, axis=0)).tolist()}
    return out


def real_ur10() -> dict:
    from impactid import api

    data = ROOT / "tests" / "data" / "ur10-ext_observer" / "no_torque.csv"
    run = api.open_log(data, robot="ur10", columns="ur10_ext_observer")
    result = api.calibrate([run], fit="auto", holdout=0.5)
    # friction only, like for like: the same command with --fit friction (same fitted half, same windows, same
    # held-out half, same observer) -- not the figure of reports/real-ur10/replay.json, written by other code
    friction = api.calibrate([run], fit="friction", holdout=0.5)
    replay = json.loads((ROOT / "reports" / "real-ur10" / "replay.json").read_text())
    names = [f"{k}{j}" for k in ("fc", "fv", "arm") for j in range(1, 7)]
    v = result.validation
    log = run.log
    start = int(round(log.n_samples * 0.5))
    split = _standstill_split({"nominal": run.model, "friction_only": friction.model.with_unidentifiable_of(run.model),
                               "calibrated": result.model.with_unidentifiable_of(run.model)}, log, start)
    return {"log": "tests/data/ur10-ext_observer/no_torque.csv (real UR10, ext_observer, MIT)",
            "command": "impactid calibrate no_torque.csv --columns ur10_ext_observer --robot ur10 --holdout 0.5",
            "friction_only_command": "the same with --fit friction",
            "held_out_s": v.seconds, "floor_p95_nm": {"nominal": v.floor_p95_nm["nominal"].tolist(),
                                                      "friction_only": friction.validation.floor_p95_nm["calibrated"].tolist(),
                                                      "friction_only_replay": replay["per_estimator"]["momentum"]
                                                      ["floor_friction"]["p95"],
                                                      "calibrated": v.floor_p95_nm["calibrated"].tolist()},
            "standstill": split, "standstill_rad_s": STANDSTILL_RAD_S,
            "friction_forms": list(result.friction_forms), "base_determined": int(result.base_determined.sum()),
            "base_count": len(result.base_names), "fit_time_s": result.fit_time_s,
            "posterior": _intervals(result, names)}


def _plant_coefficients(spec, preset) -> dict:
    """The plant's friction and rotor-inertia coefficients a calibration should recover, by parameter name."""
    truth = {}
    fric = preset.link_friction if preset.link_friction.active else preset.friction
    if fric.sigmoid:
        for k, row in enumerate(fric.sigmoid):
            truth.update({f"phi{k + 1}_{j + 1}": v for j, v in enumerate(row)})
    else:
        truth.update({f"fv{j + 1}": v for j, v in enumerate(fric.viscous)})
        truth.update({f"fc{j + 1}": v for j, v in enumerate(fric.coulomb)})
    truth.update({f"arm{j + 1}": v for j, v in enumerate(preset.armature) if j >= (2 if not spec.planar else 1)})
    return truth


def _checked(result, truth: dict) -> dict:
    inside = {}
    for name, value in truth.items():
        if name in result.names:
            lo, hi = result.interval(name)
            i = result.names.index(name)
            inside[name] = {"truth": value, "value": float(result.values[i]), "interval95": [lo, hi],
                            "z": float((result.values[i] - value) / result.std_errors[i]),
                            "inside": bool(lo <= value <= hi)}
    return inside


def simulated(robot: str, realizations: int = 1) -> dict:
    from impactid.calibration import calibrate, free_motion_floor
    from impactid.calibration.excitation import design_excitation
    from impactid.calibration.validate import validate
    from impactid.model import nominal_model
    from impactid.plant import excitation_scenario, free_scenario, simulate
    from impactid.plant.presets import plant_preset
    from impactid.robots import get_robot
    from impactid.util.stats import rate

    spec = get_robot(robot)
    nominal = nominal_model(spec)
    design = design_excitation(spec)
    preset = plant_preset("realistic", spec)
    truth = _plant_coefficients(spec, preset)

    def excited(a: int, b: int):
        return simulate(excitation_scenario(np.random.default_rng(a), sensors="realistic", robot=spec,
                                            trajectory=design.trajectory), np.random.default_rng(b)).resampled()

    log = excited(*SEEDS["excitation"])
    t0 = time.perf_counter()
    result = calibrate([log], nominal, fit="auto")
    fit_s = time.perf_counter() - t0
    a, b = SEEDS["held_out"]
    test = simulate(free_scenario(np.random.default_rng(a), duration=10.0, sensors="realistic", robot=spec),
                    np.random.default_rng(b)).resampled()
    calibrated = result.model.with_unidentifiable_of(nominal)
    check = validate(nominal, calibrated, [test], ["held-out free motion"])
    exact = plant_model(spec, nominal, preset)
    error = {k: free_motion_floor(m, test, remove_bias=True).tolist() for k, m in (("nominal", nominal),
                                                                                   ("calibrated", calibrated),
                                                                                   ("plant", exact))}
    inside = _checked(result, truth)
    # the same calibration on other realizations of the plant and its sensors (same excitation): whether the 95 %
    # intervals cover the plant's coefficients 95 % of the time -- one realization's k of n cannot say (16 honest,
    # independent 95 % intervals all cover the truth in only 44 % of realizations)
    repeats = [inside]
    for k in range(1, realizations):
        repeats.append(_checked(calibrate([excited(10 * k, 10 * k + 1)], nominal, fit="auto"), truth))
    z = np.array([x["z"] for rep in repeats for x in rep.values()])
    covered = int(sum(x["inside"] for rep in repeats for x in rep.values()))
    ratio = np.asarray(error["calibrated"]) / np.asarray(error["nominal"])
    best = np.asarray(error["plant"]) / np.asarray(error["nominal"])
    return {"robot": robot, "excite_condition_number": design.condition_number, "fit_time_s": fit_s,
            "plant_model_error_ratio": best.tolist(),
            "friction_forms": list(result.friction_forms), "base_determined": int(result.base_determined.sum()),
            "base_count": len(result.base_names), "model_error_rms_nm": error, "model_error_ratio": ratio.tolist(),
            "floor_p95_nm": {k: v.tolist() for k, v in check.floor_p95_nm.items()},
            "coefficients_inside": sum(x["inside"] for x in inside.values()), "coefficients": len(inside),
            "coefficients_checked": inside,
            "coverage": {"realizations": len(repeats), **rate(covered, int(z.size)),
                         "rms_z": float(np.sqrt(np.mean(z**2))) if z.size else None,
                         "outside": [[k, name] for k, rep in enumerate(repeats) for name, x in rep.items()
                                     if not x["inside"]]}}


def plant_model(spec, nominal, preset):
    """The model that is the plant: its rigid body (without the links it leaves out), the friction and rotor
    inertia its torque measurement sees -- the floor no calibration can go below (sensor noise and what no model
    class here holds: a load-dependent friction on the true torque, the drive's filter)."""
    from impactid.model.base import JointFriction
    from impactid.model.urdf import URDFModel
    from impactid.plant.sim import _without

    model = nominal
    if preset.plant_without:
        model = URDFModel(_without(spec.urdf(), preset.plant_without), spec.name, source="plant")
    current = preset.sensors.friction_in_measurement
    parts = [preset.link_friction] + ([preset.friction] if current else [])
    n = nominal.n_joints
    fv, fc, fs = np.zeros(n), np.zeros(n), np.zeros(n)
    sigmoid = ()
    for f in parts:
        fv += np.asarray(f.viscous, dtype=float)
        fc += np.asarray(f.coulomb, dtype=float)
        if any(f.stribeck):
            fs += np.asarray(f.stribeck, dtype=float)
        if f.sigmoid:
            sigmoid = f.sigmoid
    friction = JointFriction(viscous=tuple(fv), coulomb=tuple(fc), smoothing=parts[0].smoothing, stribeck=tuple(fs),
                             stribeck_velocity=(parts[0].stribeck_velocity,) * n, sigmoid=sigmoid)
    model = model.with_friction(friction)
    if current and any(preset.armature):
        model = model.with_armature(preset.armature)
    return model


def real_panda(folder: Path) -> dict:
    from impactid import api
    from impactid.estimators import make
    from impactid.io.log import Log
    from impactid.model.base import JointFriction
    from impactid.model.urdf import URDFModel
    from impactid.plant.presets import GAZ_SIGMOID, PANDA_WITHOUT
    from impactid.plant.sim import _without
    from impactid.calibration.validate import GAIN
    from impactid.robots import get_robot
    from scipy.signal import butter, filtfilt

    read = lambda name: np.loadtxt(folder / f"exciting_traj_{name}.txt")  # noqa: E731
    t = read("time")
    q, qd, tau = (read(name).reshape(-1, 7) for name in ("positions", "velocity", "torques"))
    raw = Log(t=t, q=q, qd=qd, tau_m=tau, meta={"robot": "panda"})
    cut = int(np.searchsorted(t - t[0], 10.0))
    spec = get_robot("panda")
    nominal = api.model_for(spec)
    parts = []
    for piece in (raw.slice(0, cut), raw.slice(cut, raw.n_samples)):
        segs, note = api.prepare_segments(piece, spec, nominal)
        parts.append(api.RobotLog(log=segs[0], robot=spec, model=nominal, note=note, source="panda",
                                  segments=tuple(segs) if len(segs) > 1 else ()))
    result = api.calibrate(parts[:1], fit="auto", validate=parts[1:])
    published = URDFModel(_without(spec.urdf(), PANDA_WITHOUT), "panda").with_friction(
        JointFriction(viscous=(0.0,) * 7, coulomb=(0.0,) * 7, sigmoid=GAZ_SIGMOID))
    held, first = parts[1].log, parts[0].log
    skip = int(round(0.5 / held.dt))

    def observer(model, log, qd=None):
        use = log if qd is None else dataclasses.replace(log, qd=qd)
        return make("momentum", gain=GAIN).reset(model, log.dt).run(use.readonly())[:, :7]

    p95 = lambda r: np.percentile(np.abs(r[skip:]), 95, axis=0)  # noqa: E731
    calibrated = result.model.with_unidentifiable_of(nominal)
    # the velocity-noise share of the floor: the observer's r is K (p - ...), p = M q_dot, so white velocity noise
    # enters r as about K M_jj times itself -- a floor no model removes (it scales with the gain and M).  Measured as
    # the p95 of r(q_dot as logged) - r(q_dot low-passed, zero phase, at NOISE_CUTOFF_HZ): what the velocity's
    # content above the cut-off alone puts into r
    b, a = butter(2, 2 * NOISE_CUTOFF_HZ * held.dt)
    smooth = filtfilt(b, a, held.qd, axis=0)
    noise = {name: p95(observer(m, held) - observer(m, held, smooth)).tolist()
             for name, m in (("published", published), ("calibrated", calibrated))}
    pub = p95(observer(published, held))
    v = result.validation
    cal = v.floor_p95_nm["calibrated"]
    return {"log": "Gaz et al.'s Panda exciting trajectory (github.com/marcocognetti/FrankaEmikaPandaDynModel, GPL-3; "
                   "read locally, not redistributed)",
            "raw": {"samples": raw.n_samples, "jitter": raw.jitter, "drops": raw.drops[0], "longest_drop_s": raw.drops[1]},
            "fit": "impactid calibrate FIRST_10S --robot panda --fit auto --validate REST", "fit_time_s": result.fit_time_s,
            "held_out_s": v.seconds, "gain_per_s": GAIN,
            "floor_p95_nm": {"nominal": v.floor_p95_nm["nominal"].tolist(), "published": pub.tolist(),
                             "calibrated": cal.tolist()},
            "calibrated_at_most_published": [bool(c <= p) for c, p in zip(cal, pub)],
            "published_first_10s_p95_nm": p95(observer(published, first)).tolist(),
            "velocity_noise_p95_nm": noise, "noise_cutoff_hz": NOISE_CUTOFF_HZ,
            "issue_published_p95_nm": ISSUE_PUBLISHED_P95,
            "friction_forms": list(result.friction_forms), "base_determined": int(result.base_determined.sum()),
            "base_count": len(result.base_names)}


def markdown(doc: dict) -> str:
    def row(label, values, digits=2):
        return f"| {label} | " + " | ".join("–" if x is None else f"{x:.{digits}f}" for x in values) + " |"

    ur = doc["real_ur10"]
    fl, st = ur["floor_p95_nm"], ur["standstill"]
    below = [c < f for c, f in zip(fl["calibrated"], fl["friction_only"])]
    lines = ["# Calibration figures", "", "Written by `tools/calibration_report.py`.", "",
             f"## Real UR10 ({ur['log']})", "", f"`{ur['command']}`: {ur['held_out_s']:.1f} s held out; "
             f"{ur['base_determined']} of {ur['base_count']} base parameters determined by the data; friction forms "
             f"{', '.join(ur['friction_forms'])}.  Friction only: {ur['friction_only_command']} (the nominal rigid "
             "body, viscous-Coulomb friction; same fitted half, held-out half and observer).", "",
             "| momentum observer p95 [N·m] | " + " | ".join(f"joint {j}" for j in range(1, 7)) + " |", "|---" * 7 + "|"]
    for key, label in (("nominal", "nominal model"), ("friction_only", "friction only"),
                       ("friction_only_replay", "friction only (reports/real-ur10/replay.json)"),
                       ("calibrated", "calibrated")):
        lines.append(row(label, fl[key]))
    lines.append("| calibrated below friction only | " + " | ".join("yes" if b else "**no**" for b in below) + " |")
    lines += ["", f"The same held-out half split at standstill (|q̇| < {ur['standstill_rad_s']:g} rad/s).  At standstill a joint's friction is static: it takes whatever value up to the "
              "breakaway level holds the joint, so no friction that is a function of the velocity -- friction-only "
              "or calibrated -- predicts it, and |r| there is the torque the drive holds.  Where a joint stands still "
              "for more than 5 % of the held-out samples (a share s), that torque sets its p95: the p95 over all samples is at "
              "least the (1 − 0.05/s) quantile of |r| over the standstill ones (the bound rows; for a model with no "
              "torque at standstill -- any odd friction on a joint without gravity, as the wrist here -- that is "
              "the quantile of |τ_m|).", "",
              "| held-out, per joint | " + " | ".join(f"joint {j}" for j in range(1, 7)) + " |", "|---" * 7 + "|",
              row("share of samples at standstill", st["standstill_share"]),
              row("mean \\|τ_m\\| at standstill [N·m]", st["standstill_abs_torque_mean_nm"])]
    for key, label in (("nominal", "nominal"), ("friction_only", "friction only"), ("calibrated", "calibrated")):
        lines.append(row(f"p95 moving, {label} [N·m]", st[key]["moving_p95_nm"]))
    for key, label in (("friction_only", "friction only"), ("calibrated", "calibrated")):
        lines.append(row(f"mean \\|r\\| at standstill, {label} [N·m]", st[key]["standstill_mean_nm"]))
    for key, label in (("friction_only", "friction only"), ("calibrated", "calibrated")):
        lines.append(row(f"p95 bound from the standstill samples alone, {label} [N·m]",
                         st[key]["p95_bound_from_standstill_nm"]))
    lines.append(row("p95 bound, any model with no torque at standstill [N·m]", st["p95_bound_zero_at_standstill_nm"]))
    for key, label in (("friction_only", "friction only"), ("calibrated", "calibrated")):
        lines.append(row(f"rms of r, all held-out samples, {label} [N·m]", st[key]["rms_nm"]))
    lines += ["", "| coefficient | " + " | ".join(f"joint {j}" for j in range(1, 7)) + " |", "|---" * 7 + "|"]
    for kind, label in (("fc", "Coulomb [N·m]"), ("fv", "viscous [N·m·s/rad]"), ("arm", "rotor inertia [kg·m²]")):
        cells = []
        for j in range(1, 7):
            p = ur["posterior"].get(f"{kind}{j}")
            cells.append("–" if p is None else f"{p['value']:.2f} [{p['interval95'][0]:.2f}, {p['interval95'][1]:.2f}]")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "## Simulated realistic plants (10 s of `impactid excite` motion, held-out free motion)", "",
              "| robot | fit [s] | model error, calibrated ÷ nominal (per joint) | the plant's own model ÷ nominal | "
              "observer p95 nominal → calibrated [N·m] | coefficients within 95 % intervals | friction forms |",
              "|---|---|---|---|---|---|---|"]
    for s in doc["simulated"]:
        lines.append(f"| {s['robot']} | {s['fit_time_s']:.1f} | {' / '.join(f'{x:.2f}' for x in s['model_error_ratio'])} | "
                     f"{' / '.join(f'{x:.2f}' for x in s['plant_model_error_ratio'])} | "
                     f"{' / '.join(f'{x:.2f}' for x in s['floor_p95_nm']['nominal'])} → "
                     f"{' / '.join(f'{x:.2f}' for x in s['floor_p95_nm']['calibrated'])} | "
                     f"{s['coefficients_inside']} of {s['coefficients']} | {', '.join(sorted(set(s['friction_forms'])))} |")
    lines += ["", "Coverage of the 95 % intervals: the same calibration on other realizations of each plant and its "
              "sensors (same excitation; realization 0 is the one above).  One realization's count cannot say whether "
              "intervals are honest (16 honest independent 95 % intervals all cover the truth in only 44 % of "
              "realizations); the coverage over realizations, and the rms of (fit − truth) / std (1 when honest), can.",
              "", "| robot | realizations | coefficients within their 95 % intervals | rms z | outside (realization: "
              "coefficient) |", "|---|---|---|---|---|"]
    for s in doc["simulated"]:
        c = s["coverage"]
        lines.append(f"| {s['robot']} | {c['realizations']} | {c['k']} of {c['n']} ({100 * c['rate']:.1f} %, 95 % interval "
                     f"{100 * c['ci95_low']:.1f}–{100 * c['ci95_high']:.1f} %) | {c['rms_z']:.2f} | "
                     f"{', '.join(f'{k}: {n}' for k, n in c['outside']) or '–'} |")
    if doc.get("real_panda"):
        p = doc["real_panda"]
        fl = p["floor_p95_nm"]
        lines += ["", f"## Real Panda ({p['log']})", "", f"`{p['fit']}` ({p['fit_time_s']:.1f} s): the raw log as recorded "
                  f"({p['raw']['samples']} samples, {p['raw']['drops']} drops up to {1e3 * p['raw']['longest_drop_s']:.1f} ms), "
                  f"resampled by the loader; {p['held_out_s']:.1f} s held out (the observer started at 10 s, scored from "
                  f"10.5 s on); momentum observer, K = {p['gain_per_s']:g} /s.", "",
                  "| p95 [N·m] | " + " | ".join(f"joint {j}" for j in range(1, 8)) + " |", "|---" * 8 + "|",
                  row("nominal (example-robot-data), held out", fl["nominal"]),
                  row("published (Gaz et al.), held out", fl["published"]),
                  row("**calibrated, held out**", fl["calibrated"]),
                  "| calibrated ≤ published, held out | " + " | ".join(
                      "yes" if b else "**no**" for b in p["calibrated_at_most_published"]) + " |",
                  row("published, on the fitted first 10 s (not held out)", p["published_first_10s_p95_nm"]),
                  row("published, as issue 26 quotes it (not reproduced)", p["issue_published_p95_nm"]),
                  row(f"velocity noise alone (q̇ above {p['noise_cutoff_hz']:g} Hz), published, held out",
                      p["velocity_noise_p95_nm"]["published"]),
                  row(f"velocity noise alone (q̇ above {p['noise_cutoff_hz']:g} Hz), calibrated, held out",
                      p["velocity_noise_p95_nm"]["calibrated"]),
                  "", "The published model is the URDF's link inertias without the hand and Gaz et al.'s sigmoid friction, "
                  "run through the same observer on the same resampled log.  The figures issue 26 quotes for it are not "
                  "reproduced under any condition tried (held-out span, observer start, gain 10-200 /s, resampling grid "
                  "1-10 ms, the raw clock taken as uniform, the model with the hand, velocity differentiated from q): the "
                  "closest are the published model's floors on the fitted first 10 s, above.  On joints 1-4 the floor is "
                  "mostly the velocity noise times the gain and M_jj, which no model removes: the issue's joint 1 and 3 "
                  "figures for the published model lie near that share alone on the held-out seconds."]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    from impactid.io.outputs import OutputFolder, check_output_folder

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--panda", type=Path, help="folder of the real Panda's exciting trajectory (optional)")
    parser.add_argument("--out", type=Path, default=ROOT / "reports" / "calibration")
    parser.add_argument("--robots", default=",".join(ROBOTS))
    parser.add_argument("--realizations", type=int, default=REALIZATIONS,
                        help="realizations of each simulated plant for the intervals' coverage (default %(default)s)")
    args = parser.parse_args(argv)
    out = check_output_folder(args.out)
    doc = {"real_ur10": real_ur10(), "simulated": [simulated(r, args.realizations) for r in args.robots.split(",")]}
    if args.panda:
        doc["real_panda"] = real_panda(args.panda)
    with OutputFolder(out, "calibration") as folder:
        folder.write_text("calibration.json", json.dumps(doc, indent=1, sort_keys=True) + "\n")
        folder.write_text("calibration.md", markdown(doc))
        folder.commit()
    print(markdown(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
