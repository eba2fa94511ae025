"""The calibration figures the README quotes: ``reports/calibration/calibration.json`` and ``calibration.md``.

* **The real UR10** (``no_torque.csv``, MIT): ``impactid calibrate --holdout 0.5`` (first half fitted, second half
  held out), against the nominal model and the friction-only fit of ``reports/real-ur10/replay.json``; the
  posterior intervals of the friction and rotor inertia.
* **The simulated realistic plants** of every robot: 10 s of ``impactid excite`` motion (its design at the
  command's default budget), calibrated with ``--fit auto``; held out: a 10 s collision-free point-to-point run of
  the same plant (other seeds).  Per joint the model error (0.2 s window-mean rms, the run's constant sensor
  bias removed: no model can know it) and the momentum observer's p95, nominal against calibrated; the fit's
  time; how many of the plant's friction and rotor-inertia coefficients lie within their 95 % intervals.
* **The real Panda** (optional, ``--panda DIR``: Gaz et al.'s exciting trajectory, GPL-3, read locally and never
  copied): the raw log as recorded, ``--fit auto`` on its first 10 s, held-out floors on the rest against the
  published identified model (the URDF's link inertias without the hand, the paper's sigmoid friction) in the
  same observer.

Usage: ``python tools/calibration_report.py [--panda DIR] [--out reports/calibration]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("planar3", "panda", "iiwa", "ur5", "ur10")
SEEDS = {"excitation": (0, 1), "held_out": (2, 3)}


def _intervals(result, names):
    out = {}
    for name in names:
        if name in result.names:
            lo, hi = result.interval(name)
            out[name] = {"value": float(result.values[result.names.index(name)]), "interval95": [lo, hi]}
    return out


def real_ur10() -> dict:
    from impactid import api

    data = ROOT / "tests" / "data" / "ur10-ext_observer" / "no_torque.csv"
    run = api.open_log(data, robot="ur10", columns="ur10_ext_observer")
    result = api.calibrate([run], fit="auto", holdout=0.5)
    replay = json.loads((ROOT / "reports" / "real-ur10" / "replay.json").read_text())
    friction_only = replay["per_estimator"]["momentum"]["floor_friction"]["p95"]
    names = [f"{k}{j}" for k in ("fc", "fv", "arm") for j in range(1, 7)]
    v = result.validation
    return {"log": "tests/data/ur10-ext_observer/no_torque.csv (real UR10, ext_observer, MIT)",
            "command": "impactid calibrate no_torque.csv --columns ur10_ext_observer --robot ur10 --holdout 0.5",
            "held_out_s": v.seconds, "floor_p95_nm": {"nominal": v.floor_p95_nm["nominal"].tolist(),
                                                      "friction_only": friction_only,
                                                      "calibrated": v.floor_p95_nm["calibrated"].tolist()},
            "friction_forms": list(result.friction_forms), "base_determined": int(result.base_determined.sum()),
            "base_count": len(result.base_names), "fit_time_s": result.fit_time_s,
            "posterior": _intervals(result, names)}


def simulated(robot: str) -> dict:
    from impactid.calibration import calibrate, free_motion_floor
    from impactid.calibration.excitation import design_excitation
    from impactid.calibration.validate import validate
    from impactid.model import nominal_model
    from impactid.plant import excitation_scenario, free_scenario, simulate
    from impactid.plant.presets import plant_preset
    from impactid.robots import get_robot

    spec = get_robot(robot)
    nominal = nominal_model(spec)
    design = design_excitation(spec)
    a, b = SEEDS["excitation"]
    log = simulate(excitation_scenario(np.random.default_rng(a), sensors="realistic", robot=spec,
                                       trajectory=design.trajectory), np.random.default_rng(b)).resampled()
    t0 = time.perf_counter()
    result = calibrate([log], nominal, fit="auto")
    fit_s = time.perf_counter() - t0
    a, b = SEEDS["held_out"]
    test = simulate(free_scenario(np.random.default_rng(a), duration=10.0, sensors="realistic", robot=spec),
                    np.random.default_rng(b)).resampled()
    calibrated = result.model.with_unidentifiable_of(nominal)
    check = validate(nominal, calibrated, [test], ["held-out free motion"])
    preset = plant_preset("realistic", spec)
    exact = plant_model(spec, nominal, preset)
    error = {k: free_motion_floor(m, test, remove_bias=True).tolist() for k, m in (("nominal", nominal),
                                                                                   ("calibrated", calibrated),
                                                                                   ("plant", exact))}
    truth = {}
    fric = preset.link_friction if preset.link_friction.active else preset.friction
    if fric.sigmoid:
        for k, row in enumerate(fric.sigmoid):
            truth.update({f"phi{k + 1}_{j + 1}": v for j, v in enumerate(row)})
    else:
        truth.update({f"fv{j + 1}": v for j, v in enumerate(fric.viscous)})
        truth.update({f"fc{j + 1}": v for j, v in enumerate(fric.coulomb)})
    truth.update({f"arm{j + 1}": v for j, v in enumerate(preset.armature) if j >= (2 if not spec.planar else 1)})
    inside = {}
    for name, value in truth.items():
        if name in result.names:
            lo, hi = result.interval(name)
            inside[name] = {"truth": value, "value": float(result.values[result.names.index(name)]),
                            "interval95": [lo, hi], "inside": bool(lo <= value <= hi)}
    ratio = np.asarray(error["calibrated"]) / np.asarray(error["nominal"])
    best = np.asarray(error["plant"]) / np.asarray(error["nominal"])
    return {"robot": robot, "excite_condition_number": design.condition_number, "fit_time_s": fit_s,
            "plant_model_error_ratio": best.tolist(),
            "friction_forms": list(result.friction_forms), "base_determined": int(result.base_determined.sum()),
            "base_count": len(result.base_names), "model_error_rms_nm": error, "model_error_ratio": ratio.tolist(),
            "floor_p95_nm": {k: v.tolist() for k, v in check.floor_p95_nm.items()},
            "coefficients_inside": sum(x["inside"] for x in inside.values()), "coefficients": len(inside),
            "coefficients_checked": inside}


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
    from impactid.robots import get_robot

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
    held = parts[1].log
    skip = int(round(0.5 / held.dt))
    r = make("momentum", gain=100.0).reset(published, held.dt).run(held.readonly())
    pub = np.percentile(np.abs(r[skip:]), 95, axis=0)
    v = result.validation
    return {"log": "Gaz et al.'s Panda exciting trajectory (github.com/marcocognetti/FrankaEmikaPandaDynModel, GPL-3; "
                   "read locally, not redistributed)",
            "raw": {"samples": raw.n_samples, "jitter": raw.jitter, "drops": raw.drops[0], "longest_drop_s": raw.drops[1]},
            "fit": "impactid calibrate FIRST_10S --robot panda --fit auto --validate REST", "fit_time_s": result.fit_time_s,
            "floor_p95_nm": {"nominal": v.floor_p95_nm["nominal"].tolist(), "published": pub.tolist(),
                             "calibrated": v.floor_p95_nm["calibrated"].tolist()},
            "issue_published_p95_nm": [1.57, 3.92, 1.66, 1.99, 0.27, 0.26, 0.10],
            "friction_forms": list(result.friction_forms), "base_determined": int(result.base_determined.sum()),
            "base_count": len(result.base_names)}


def markdown(doc: dict) -> str:
    def row(label, values, digits=2):
        return f"| {label} | " + " | ".join(f"{x:.{digits}f}" for x in values) + " |"

    ur = doc["real_ur10"]
    lines = ["# Calibration figures", "", "Written by `tools/calibration_report.py`.", "",
             f"## Real UR10 ({ur['log']})", "", f"`{ur['command']}`: {ur['held_out_s']:.1f} s held out; "
             f"{ur['base_determined']} of {ur['base_count']} base parameters determined by the data; friction forms "
             f"{', '.join(ur['friction_forms'])}.", "", "| momentum observer p95 [N·m] | " + " | ".join(
                 f"joint {j}" for j in range(1, 7)) + " |", "|---" * 7 + "|"]
    for key, label in (("nominal", "nominal model"), ("friction_only", "friction only (replay)"),
                       ("calibrated", "calibrated")):
        lines.append(row(label, ur["floor_p95_nm"][key]))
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
    if doc.get("real_panda"):
        p = doc["real_panda"]
        lines += ["", f"## Real Panda ({p['log']})", "", f"`{p['fit']}` ({p['fit_time_s']:.1f} s): the raw log as recorded "
                  f"({p['raw']['samples']} samples, {p['raw']['drops']} drops up to {1e3 * p['raw']['longest_drop_s']:.1f} ms).",
                  "", "| held-out p95 [N·m] | " + " | ".join(f"joint {j}" for j in range(1, 8)) + " |", "|---" * 8 + "|",
                  row("nominal (example-robot-data)", p["floor_p95_nm"]["nominal"]),
                  row("published (Gaz et al.), measured here", p["floor_p95_nm"]["published"]),
                  row("published, as the issue quoted it", p["issue_published_p95_nm"]),
                  row("calibrated", p["floor_p95_nm"]["calibrated"])]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    from impactid.io.outputs import OutputFolder, check_output_folder

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--panda", type=Path, help="folder of the real Panda's exciting trajectory (optional)")
    parser.add_argument("--out", type=Path, default=ROOT / "reports" / "calibration")
    parser.add_argument("--robots", default=",".join(ROBOTS))
    args = parser.parse_args(argv)
    out = check_output_folder(args.out)
    doc = {"real_ur10": real_ur10(), "simulated": [simulated(r) for r in args.robots.split(",")]}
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
