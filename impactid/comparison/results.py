"""The results document of a benchmark: the runner's raw runs turned into metrics with intervals.

:func:`build_results` is the only producer of ``results.json``'s content (:func:`dumps` its bytes);
:mod:`impactid.report` renders it and never simulates or runs an estimator on data.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

import impactid
from impactid.comparison.metrics import estimator_metrics
from impactid.comparison.paper import PAPER_BANDS
from impactid.comparison.scenarios import ScenarioSet
from impactid.estimators.base import frequency_response


def _estimator_info(s: ScenarioSet) -> dict[str, dict[str, Any]]:
    from impactid.estimators import get_class

    out = {}
    for spec, variant, label in s.labels():
        cls = get_class(spec.id)
        out[label] = {
            "id": spec.id,
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in spec.params},
            "output": cls.output,
            "method": cls.method_for(dict(spec.params)),
            "needs": sorted(cls.needs),
            "uses": sorted(cls.uses),
            "declares_residual_dynamics": bool(cls.declares_residual_dynamics()),
            "plugin": not cls.__module__.startswith("impactid."),
            "model": variant,
            "variant_of": spec.label,
        }
    return out


def _frequency_responses(infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
    from impactid.estimators import make
    from impactid.model.planar3 import Planar3Model
    from impactid.robots.planar_arm import RobotParams

    model = Planar3Model.from_params(RobotParams())
    dt = 1e-3
    hz = np.logspace(-1, np.log10(0.45 / dt), 120)
    out = {}
    for label, info in infos.items():
        if info["output"] == "scalar" or info["model"] != "nominal":
            continue
        try:
            est = make(info["id"], **{k: tuple(v) if isinstance(v, list) else v for k, v in info["params"].items()})
            matrices = est.reset(model, dt).residual_matrices()
        except Exception:  # noqa: BLE001 - a plugin that cannot describe itself is left out of the figure
            continue
        if matrices is None:
            continue
        resp = frequency_response(matrices, dt, 2 * np.pi * hz)
        diag = np.stack([resp[:, j, j] for j in range(min(resp.shape[1], resp.shape[2]))])
        out[label] = {
            "frequency_hz": hz.round(6).tolist(),
            "magnitude_db": np.round(20 * np.log10(np.maximum(np.abs(diag), 1e-12)), 6).tolist(),
            "phase_deg": np.round(np.degrees(np.unwrap(np.angle(diag), axis=1)), 6).tolist(),
        }
    return out


def _plant_structure(s: ScenarioSet) -> dict[str, Any]:
    """The plant's friction and sensor model of a set, as stored in results.json (what sets the floors)."""
    from impactid.plant.scenario import sensor_preset
    from impactid.robots import get_robot

    spec = get_robot(s.robot)
    preset = sensor_preset(s.sensors, spec)
    return {"plant_friction": preset.friction.to_dict(), "plant_sensors": preset.sensors.to_dict(),
            "plant": preset.to_dict(), "links_home": link_segments(spec)}


def link_segments(spec: Any) -> list[list[list[float]]]:
    """Each link at the robot's home pose as a segment (start, end) in the world, m, for figures: from its
    joint to the next one (the last link: twice its collision surface's centroid)."""
    from impactid.model import nominal_model
    from impactid.model.geometry import robot_surfaces

    model = nominal_model(spec)
    q = spec.home_pose()
    poses = [model.link_pose(q, k) for k in range(1, spec.n_joints + 1)]
    starts = [np.asarray(p, dtype=float) for _, p in poses]
    if spec.planar:
        ends = starts[1:] + [model.world_point(q, spec.n_joints, np.array([model.lengths[-1], 0.0, 0.0]))]
    else:
        last = robot_surfaces(spec)[-1]
        centroid = np.zeros(3) if last is None else np.asarray(last.vertices, dtype=float).mean(axis=0)
        rot, origin = poses[-1]
        ends = starts[1:] + [np.asarray(origin) + 2.0 * (np.asarray(rot) @ centroid)]
    return [[np.round(a, 6).tolist(), np.round(b, 6).tolist()] for a, b in zip(starts, ends)]


def structure_match(s: ScenarioSet, variant: str) -> bool:
    """Whether the estimators' model has exactly the plant's structure (then errors measure the simulator).

    True for the calibrated variant when every effect of the plant is in the model class (rigid body,
    viscous and tanh-Coulomb friction), and for an exact nominal model on a plant without unmodelled
    effects.
    """
    from impactid.plant.scenario import sensor_preset
    from impactid.robots import get_robot

    preset = sensor_preset(s.sensors, get_robot(s.robot))
    if variant == "calibrated":
        return bool(preset.in_model_class)
    return bool(s.exact_model and not preset.active)


def build_results(raw: dict[str, Any], seed: int, quick: bool, workers: int, speed: dict[str, Any]) -> dict[str, Any]:
    """The results document from the runner's output (timing-dependent figures under ``timing``)."""
    from impactid.robots import get_robot

    scenarios: dict[str, Any] = {}
    estimators: dict[str, Any] = {}
    examples: dict[str, Any] = {}
    cost: dict[str, dict[str, float]] = {}
    phase_cpu: dict[str, float] = {"simulate": raw.get("excitation_cpu_s", {}).get("simulate", 0.0), "estimate": 0.0,
                                   "stage": 0.0}
    for s in raw["sets"]:
        runs = raw["runs"][s.name]
        infos = _estimator_info(s)
        for label, info in infos.items():
            if label in estimators and estimators[label] != info:
                raise ValueError(f"estimator label {label!r} means different estimators in different sets")
            estimators[label] = info
        for r in runs:
            for k, v in r.get("phase_s", {}).items():
                phase_cpu[k] = phase_cpu.get(k, 0.0) + v
        impact_runs = [r for r in runs if r["kind"] == "impact"]
        untouched = sum(any(x.get("no_contact") for x in r.get("records", [])) for r in impact_runs)
        free_runs = [r for r in runs if r["kind"] == "free"]
        free_hours = sum(r["duration_s"] for r in free_runs) / 3600.0
        n_joints = get_robot(s.robot).n_joints
        per_label: dict[str, Any] = {}
        records: dict[str, list[dict[str, Any]]] = {}
        for _, variant, label in s.labels():
            failures = [r["failed"][label] for r in runs if label in r.get("failed", {})]
            if failures:
                per_label[label] = {"failed": f"{len(failures)} of {len(runs)} runs: {failures[0]}"}
                records[label] = []
                continue
            imp_recs = [next(x for x in r["records"] if x["label"] == label) for r in impact_runs]
            free_recs = [next(x for x in r["records"] if x["label"] == label) for r in free_runs]
            per_label[label] = estimator_metrics(imp_recs, free_recs, infos[label]["output"], free_hours, n_joints,
                                                 s.planar, seed=seed, name=f"{s.name}/{label}")
            per_label[label]["structure_match"] = structure_match(s, variant)
            records[label] = imp_recs
        cost[s.name] = {label: float(np.median([r["cost"][label] for r in runs if label in r["cost"]]))
                        for _, _, label in s.labels() if any(label in r["cost"] for r in runs)}
        floors = {v: [r["floor_nm"][v] for r in free_runs if v in r.get("floor_nm", {})] for v in s.models}
        scenarios[s.name] = {
            "description": s.description,
            "robot": s.robot,
            "planar": s.planar,
            "sensors": s.sensors,
            "links": list(s.links),
            "model_error": ({"length_m": s.length_error_m, "mass_kg": s.mass_error_kg} if s.planar else
                            {"mass_rel": s.mass_error_rel, "com_m": s.com_error_m, "inertia_rel": s.inertia_error_rel}),
            "runs": {"impact": len(impact_runs) - untouched, "free": len(free_runs),
                     "calibration": sum(r["kind"] == "calibration" for r in runs), "without_contact": untouched},
            "free_motion_hours": free_hours,
            "thresholds": raw["thresholds"][s.name],
            "models": list(s.models),
            "structure_match": {v: structure_match(s, v) for v in s.models},
            **_plant_structure(s),
            "free_motion_floor_nm": {
                v: {"median": np.median(f, axis=0).tolist(), "max": np.max(f, axis=0).tolist()} for v, f in floors.items() if f
            },
            "calibration": raw["calibrated"].get(s.name),
            "estimators": per_label,
            "impacts": [r["impact"] for r in impact_runs],
            "records": records,
        }
        example = next((r["example"] for r in impact_runs if "example" in r), None)
        if example is not None:
            examples[s.name] = example
    return {
        "impactid_version": impactid.__version__,
        "order": {"sets": [s.name for s in raw["sets"]], "estimators": list(estimators)},
        "seed": seed,
        "quick": quick,
        "paper_bands": PAPER_BANDS,
        "scenarios": scenarios,
        "estimators": estimators,
        "examples": examples,
        "frequency_response": _frequency_responses(estimators),
        "anchors": raw.get("anchors", {}),
        "tuned_thresholds": raw.get("tuned", {}),
        "failed_tasks": raw.get("failed_tasks", 0),
        "timing": {"wall_s": raw["wall_s"], "workers": workers, "executor": raw.get("executor", {}),
                   "phases_s": dict(raw["phases_s"]), "cpu_s": phase_cpu, "cost_us_per_sample": cost,
                   "simulation_only_s": phase_cpu.get("simulate", 0.0) / max(workers, 1),
                   "speed": speed},
    }


def dumps(results: dict[str, Any]) -> str:
    """results.json text (sorted keys, so equal results are equal bytes).  A figure that is not finite (an
    undefined ratio, a conditioning of a degenerate window) is written as null, and its path is listed under
    ``non_finite`` so that no such value passes unseen."""
    found: list[str] = []

    def clean(value: Any, path: str) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            found.append(path)
            return None
        if isinstance(value, dict):
            return {k: clean(v, f"{path}/{k}") for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{path}/{i}") for i, v in enumerate(value)]
        return value

    out = clean(results, "")
    if found:
        out["non_finite"] = sorted(set(found) | set(results.get("non_finite") or ()))
    return json.dumps(out, indent=1, sort_keys=True, allow_nan=False) + "\n"
