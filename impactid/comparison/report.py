"""The benchmark's outputs: results.json, table3.md, report.md, a self-contained report.html, figures.

:func:`build_results` turns the runner's raw runs into the results document; :func:`write_outputs`
writes every file into a temporary folder and swaps it in whole, so a failure leaves nothing
half-written; :func:`render` re-renders the report of a stored ``results.json`` without simulating.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import impactid
from impactid.comparison import figures, table3
from impactid.comparison.metrics import ERROR_METRICS, estimator_metrics, paper_band_score
from impactid.comparison.scenarios import ScenarioSet
from impactid.estimators import get_class, make
from impactid.estimators.base import frequency_response
from impactid.model.planar3 import Planar3Model
from impactid.robot import RobotParams

PAPER_BANDS = {
    "tau_ext_error_nm": {"mean": 0.137, "ci95": 0.22},
    "force_error_n": {"mean": 0.07, "ci95": 1.08},
    "angle_error_deg": {"mean": 0.24, "ci95": 1.0},
    "d_c_error_m": {"mean": 0.042, "ci95": 0.19},
}
"""The paper's reported errors (Section 3: mean and 95 % half-width)."""


class ResultsError(ValueError):
    """A results folder that cannot be rendered (one-line message)."""


def _estimator_info(s: ScenarioSet) -> dict[str, dict[str, Any]]:
    out = {}
    for spec, variant, label in s.labels():
        cls = get_class(spec.id)
        out[label] = {
            "id": spec.id,
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in spec.params},
            "output": cls.output,
            "method": cls.method,
            "needs": sorted(cls.needs),
            "uses": sorted(cls.uses),
            "model": variant,
            "variant_of": spec.label,
        }
    return out


def _frequency_responses(infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
    model = Planar3Model.from_params(RobotParams())
    dt = 1e-3
    hz = np.logspace(-1, np.log10(0.45 / dt), 120)
    out = {}
    for label, info in infos.items():
        if info["output"] == "scalar" or info["model"] != "nominal":
            continue
        est = make(info["id"], **{k: tuple(v) if isinstance(v, list) else v for k, v in info["params"].items()})
        system = est.reset(model, dt).residual_system()
        if system is None:
            continue
        resp = frequency_response(system, dt, 2 * np.pi * hz)
        diag = np.stack([resp[:, j, j] for j in range(min(resp.shape[1], resp.shape[2]))])
        out[label] = {
            "frequency_hz": hz.round(6).tolist(),
            "magnitude_db": np.round(20 * np.log10(np.maximum(np.abs(diag), 1e-12)), 6).tolist(),
            "phase_deg": np.round(np.degrees(np.unwrap(np.angle(diag), axis=1)), 6).tolist(),
        }
    return out


def build_results(raw: dict[str, Any], seed: int, quick: bool, workers: int, speed: dict[str, Any]) -> dict[str, Any]:
    """The results document from the runner's output (timing-dependent figures under ``timing``)."""
    scenarios: dict[str, Any] = {}
    estimators: dict[str, Any] = {}
    examples: dict[str, Any] = {}
    cost: dict[str, dict[str, float]] = {}
    for s in raw["sets"]:
        runs = raw["runs"][s.name]
        infos = _estimator_info(s)
        for label, info in infos.items():
            if label in estimators and estimators[label] != info:
                raise ValueError(f"estimator label {label!r} means different estimators in different sets")
            estimators[label] = info
        impact_runs = [r for r in runs if r["kind"] == "impact"]
        free_runs = [r for r in runs if r["kind"] == "free"]
        per_label: dict[str, Any] = {}
        records: dict[str, list[dict[str, Any]]] = {}
        for _, _, label in s.labels():
            imp_recs = [next(x for x in r["records"] if x["label"] == label) for r in impact_runs]
            free_recs = [next(x for x in r["records"] if x["label"] == label) for r in free_runs]
            per_label[label] = estimator_metrics(imp_recs, free_recs, infos[label]["output"])
            records[label] = imp_recs
        cost[s.name] = {
            label: float(np.median([r["cost"][label] for r in runs])) for _, _, label in s.labels()
        }
        floors = {v: [r["floor_nm"][v] for r in free_runs] for v in s.models} if free_runs else {}
        scenarios[s.name] = {
            "description": s.description,
            "sensors": s.sensors,
            "links": list(s.links),
            "model_error": {"length_m": s.length_error_m, "mass_kg": s.mass_error_kg},
            "runs": {"impact": len(impact_runs), "free": len(free_runs),
                     "calibration": sum(r["kind"] == "calibration" for r in runs)},
            "thresholds": raw["thresholds"][s.name],
            "models": list(s.models),
            "free_motion_floor_nm": {
                v: {"median": np.median(f, axis=0).tolist(), "max": np.max(f, axis=0).tolist()} for v, f in floors.items()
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
        "timing": {"wall_s": raw["wall_s"], "workers": workers, "cost_us_per_sample": cost, "speed": speed},
    }


# ------------------------------------------------------------------------------------ rendering
def set_names(results: dict[str, Any]) -> list[str]:
    """Scenario sets in benchmark order (results.json stores keys sorted)."""
    return [n for n in results["order"]["sets"] if n in results["scenarios"]]


def labels_of(results: dict[str, Any], table: dict[str, Any]) -> list[str]:
    """The estimator labels present in ``table``, in benchmark order."""
    return [label for label in results["order"]["estimators"] if label in table]


def _times(factor: float) -> str:
    """A ratio for a table: one decimal, or "≥ 1000×" past what is meaningful (exact-model cases)."""
    return "≥ 1000×" if factor >= 1000 else f"{factor:.1f}×"


def _paper_comparison(results: dict[str, Any]) -> list[str]:
    if "paper" not in results["scenarios"]:
        return []
    lines = [
        "| estimator | " + " | ".join(f"{k} (paper {PAPER_BANDS[k]['ci95']:g})" for k in ERROR_METRICS) + " |",
        "|---|" + "---|" * len(ERROR_METRICS),
    ]
    table = results["scenarios"]["paper"]["estimators"]
    for label in labels_of(results, table):
        m = table[label]
        if results["estimators"][label]["output"] == "scalar":
            continue
        cells = []
        for key in ERROR_METRICS:
            score = paper_band_score(m[key])
            if score is None:
                cells.append("—")
            else:
                factor = PAPER_BANDS[key]["ci95"] / score if score > 0 else float("inf")
                cells.append(f"{score:.3g} ({_times(factor)} better)" if factor >= 1 else f"{score:.3g} ({_times(1 / factor)} worse)")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def _calibration_table(results: dict[str, Any]) -> list[str]:
    rows = []
    for name in set_names(results):
        sc = results["scenarios"][name]
        cal, floor = sc.get("calibration"), sc.get("free_motion_floor_nm", {})
        if not cal or "calibrated" not in floor or "nominal" not in floor:
            continue
        nominal, calibrated = np.asarray(floor["nominal"]["median"]), np.asarray(floor["calibrated"]["median"])
        ratio = float(np.linalg.norm(nominal) / max(np.linalg.norm(calibrated), 1e-300))
        fit = cal["fit"]
        lengths = cal["model"]["lengths"]
        rows.append(
            f"| {name} | {fit['condition_number']:.3g} | {fit['fit_rms_nm']:.3g} | {lengths[0]:.5f}, {lengths[1]:.5f} | "
            f"{', '.join(f'{x:.3f}' for x in nominal)} | {', '.join(f'{x:.3f}' for x in calibrated)} | {_times(ratio)} |"
        )
    if not rows:
        return []
    return [
        "| set | condition number | fit residual [N·m] | l1, l2 from the fit [m] | free-motion floor, nominal [N·m] | "
        "free-motion floor, calibrated [N·m] | drop |",
        "|---|---|---|---|---|---|---|",
    ] + rows


def _summary_table(results: dict[str, Any], name: str) -> list[str]:
    sc = results["scenarios"][name]
    lines = [
        "| estimator | detection | false alarms | isolation | identification | delay median / p95 [ms] | \\|F\\| error [N] | α error [°] | d_c error [m] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def pct(x: float | None) -> str:
        return "—" if x is None else f"{100 * x:.0f} %"

    def bnd(m: dict[str, Any], digits: int) -> str:
        return "—" if m["n"] == 0 else f"{m['mean']:+.{digits}f} ± {m['ci95']:.{digits}f}"

    for label in labels_of(results, sc["estimators"]):
        m = sc["estimators"][label]
        delay = m["detection_delay_ms"]
        d = "—" if delay["median"] is None else f"{delay['median']:.1f} / {delay['p95']:.1f}"
        lines.append(
            f"| {label} | {pct(m['detection_rate'])} | {pct(m['false_alarm_rate'])} | {pct(m['isolation_accuracy'])} | "
            f"{pct(m['identification_rate'])} | {d} | {bnd(m['force_error_n'], 2)} | {bnd(m['angle_error_deg'], 2)} | "
            f"{bnd(m['d_c_error_m'], 4)} |"
        )
    return lines


def _sections(results: dict[str, Any], figure_paths: dict[str, str]) -> list[tuple[str, Any]]:
    """The report as (kind, content) blocks, rendered to Markdown and HTML alike."""
    mode = "quick" if results["quick"] else "full"
    blocks: list[tuple[str, Any]] = [
        ("h1", "impactid benchmark report"),
        ("p", f"impactid {results['impactid_version']}, seed {results['seed']}, {mode} run, "
              f"{results['timing']['workers']} worker(s), {results['timing']['wall_s']:.0f} s wall time. Every "
              "estimator saw the same simulated logs; the identification stage is shared. Errors are estimate − "
              "truth as mean ± 1.96σ (the paper's 95 % band)."),
        ("h2", "Table 3, generated"),
        ("table", table3.render(results).strip().splitlines()),
    ]
    paper = _paper_comparison(results)
    if paper:
        blocks += [("h2", "Against the paper's bands (paper set: |mean| + 1.96σ)"), ("table", paper)]
    for name in set_names(results):
        sc = results["scenarios"][name]
        runs = sc["runs"]
        blocks += [
            ("h2", f"Scenario set `{name}`"),
            ("p", f"{sc['description']}. {runs['impact']} impact runs, {runs['free']} collision-free runs, "
                  f"{runs['calibration']} calibration runs (thresholds)."),
            ("table", _summary_table(results, name)),
        ]
        for key, caption in (
            (f"snapshot_{name}", "The arm at the impact's peak with the true force (red) and each estimate (dashed), as the paper's Fig. 3."),
            (f"residuals_{name}", "Residuals of the first impact run against the true external torque, with thresholds."),
            (f"errors_{name}", "Error distributions over the impact runs."),
            (f"delay_{name}", "Detection delay against the impact's peak force."),
        ):
            if key in figure_paths:
                blocks.append(("img", (figure_paths[key], caption)))
    calib = _calibration_table(results)
    if calib:
        blocks += [
            ("h2", "Self-calibrated model"),
            ("p", "Each set's model is identified from one 10 s collision-free excitation run of its plant and "
                  "sensors (impactid calibrate: windowed momentum increments, no q̈). The free-motion floor is the "
                  "RMS torque error per joint over 0.2 s windows on the collision-free runs (white noise averages "
                  "out; model error and unmodelled friction do not)."),
            ("table", calib),
        ]
    if "frequency" in figure_paths:
        blocks += [("h2", "Residual dynamics"),
                   ("img", (figure_paths["frequency"], "Frequency responses τ_ext → τ̂ of the linear estimators (joint 1)."))]
    return blocks


def _markdown(blocks: list[tuple[str, Any]]) -> str:
    out = []
    for kind, content in blocks:
        if kind == "h1":
            out.append(f"# {content}\n")
        elif kind == "h2":
            out.append(f"## {content}\n")
        elif kind == "p":
            out.append(f"{content}\n")
        elif kind == "table":
            out.append("\n".join(content) + "\n")
        elif kind == "img":
            path, caption = content
            out.append(f"![{caption}]({path})\n\n*{caption}*\n")
    return "\n".join(out)


def _inline_md(text: str) -> str:
    text = html.escape(text, quote=False).replace("\\|", "|")
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return text.replace("&lt;br&gt;", "<br>")


def _html(blocks: list[tuple[str, Any]], folder: Path) -> str:
    body = []
    for kind, content in blocks:
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{_inline_md(content)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_md(content)}</p>")
        elif kind == "table":
            rows = [r for r in content if r.startswith("|") and not re.fullmatch(r"\|(-+\|)+", r.replace("---", "-"))]
            notes = [r for r in content if not r.startswith("|") and r.strip()]
            cells = [re.split(r"(?<!\\)\|", r.strip())[1:-1] for r in rows]
            head = "".join(f"<th>{_inline_md(c.strip())}</th>" for c in cells[0])
            trs = "".join("<tr>" + "".join(f"<td>{_inline_md(c.strip())}</td>" for c in row) + "</tr>" for row in cells[1:])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            body.extend(f"<p class='note'>{_inline_md(n)}</p>" for n in notes)
        elif kind == "img":
            path, caption = content
            data = base64.b64encode((folder / path).read_bytes()).decode()
            body.append(f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(caption)}'>"
                        f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    style = (
        "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:13px;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 6px;"
        "vertical-align:top}th{background:#f3f3f3}img{max-width:100%}figcaption{font-size:13px;color:#555}"
        ".note{font-size:12px;color:#555}code{background:#f3f3f3;padding:0 3px}"
    )
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>impactid benchmark report</title>"
            f"<style>{style}</style></head><body>" + "\n".join(body) + "</body></html>\n")


def _draw_figures(results: dict[str, Any], folder: Path) -> dict[str, str]:
    paths: dict[str, str] = {}
    for name in set_names(results):
        sc = results["scenarios"][name]
        example = results["examples"].get(name)
        if example is not None:
            example = {**example, "estimators": {k: example["estimators"][k] for k in labels_of(results, example["estimators"])}}
        records = {k: sc["records"][k] for k in labels_of(results, sc["records"])}
        if example is not None:
            figures.arm_snapshot(example, folder / "figures" / f"snapshot_{name}.png", f"{name}: impact on link {example['impact']['link']}")
            paths[f"snapshot_{name}"] = f"figures/snapshot_{name}.png"
            figures.residual_traces(example, folder / "figures" / f"residuals_{name}.png", f"{name}: residuals")
            paths[f"residuals_{name}"] = f"figures/residuals_{name}.png"
        if sc["impacts"]:
            figures.error_distributions(records, folder / "figures" / f"errors_{name}.png", f"{name}: errors (estimate − truth)")
            paths[f"errors_{name}"] = f"figures/errors_{name}.png"
            figures.delay_vs_force(records, sc["impacts"], folder / "figures" / f"delay_{name}.png", f"{name}: detection delay")
            paths[f"delay_{name}"] = f"figures/delay_{name}.png"
    if results.get("frequency_response"):
        responses = {k: results["frequency_response"][k] for k in labels_of(results, results["frequency_response"])}
        figures.frequency_responses(responses, folder / "figures" / "frequency_response.png")
        paths["frequency"] = "figures/frequency_response.png"
    return paths


def _render_into(results: dict[str, Any], folder: Path) -> None:
    paths = _draw_figures(results, folder)
    blocks = _sections(results, paths)
    (folder / "table3.md").write_text(table3.render(results))
    (folder / "report.md").write_text(_markdown(blocks))
    (folder / "report.html").write_text(_html(blocks, folder))


def dumps(results: dict[str, Any]) -> str:
    """results.json text (sorted keys, so equal results are equal bytes)."""
    return json.dumps(results, indent=1, sort_keys=True, allow_nan=False) + "\n"


def _swap_in(tmp: Path, out: Path) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; the output folder is an ordinary one
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.rename(out, old / out.name)
    os.rename(tmp, out)
    if old is not None:
        shutil.rmtree(old)


def write_outputs(results: dict[str, Any], out: Path) -> None:
    """Write results.json, table3.md, report.md, report.html and figures/ to ``out`` (all or nothing)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        text = dumps(results)
        (tmp / "results.json").write_text(text)
        _render_into(json.loads(text), tmp)  # render what is stored, exactly as `impactid report` will
        _swap_in(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def load_results(folder: Path) -> dict[str, Any]:
    """The stored results of a benchmark folder."""
    path = Path(folder) / "results.json"
    if not path.is_file():
        raise ResultsError(f"{folder}: no results.json (run impactid bench first)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    for key in ("scenarios", "estimators", "examples", "timing", "quick", "seed", "order"):
        if key not in data:
            raise ResultsError(f"{path}: missing {key!r}; not an impactid results file")
    return data


def render(folder: Path) -> None:
    """Re-render table3.md, report.md, report.html and the figures of ``folder`` from its results.json."""
    folder = Path(folder)
    results = load_results(folder)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.render-", dir=folder.parent))
    try:
        shutil.copy2(folder / "results.json", tmp / "results.json")
        _render_into(results, tmp)
        _swap_in(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
