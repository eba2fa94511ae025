"""The report's figures, drawn from the stored results only (never by simulating).

Each function takes the results dictionary (or a part of it) and a path, writes one PNG and returns
the path.  matplotlib runs on the non-interactive Agg backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]
DPI = 110


def _color(i: int) -> str:
    return COLORS[i % len(COLORS)]


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def _joints(q: np.ndarray, lengths: list[float]) -> np.ndarray:
    phi = np.cumsum(q)
    pts = np.zeros((4, 2))
    pts[1:, 0] = np.cumsum(np.asarray(lengths) * np.cos(phi))
    pts[1:, 1] = np.cumsum(np.asarray(lengths) * np.sin(phi))
    return pts


def arm_snapshot(example: dict[str, Any], path: Path, title: str) -> Path:
    """The paper's Fig. 3: the arm at the impact's peak, the true force and every estimate."""
    q = np.asarray(example["q_at_peak"])
    lengths = example["lengths"]
    pts = _joints(q, lengths)
    imp = example["impact"]
    link, d = imp["link"], imp["d"]
    phi = np.cumsum(q)[link - 1]
    contact = pts[link - 1] + d * np.array([np.cos(phi), np.sin(phi)])
    scale = 0.4 / max(imp["magnitude"], 1.0)  # m per N: the true force draws 0.4 m long
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    ax.plot(pts[:, 0], pts[:, 1], "-", color="0.45", lw=9, solid_capstyle="round", zorder=1)
    ax.plot(pts[:3, 0], pts[:3, 1], "o", color="0.2", ms=8, zorder=2)
    ax.plot(*pts[3], "s", color="0.2", ms=9, zorder=2)
    f_true = np.asarray(example["force_at_peak"])[[0, 2]]
    ax.annotate("", xy=contact, xytext=contact - scale * f_true,
                arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2.5), zorder=3)
    handles = [plt.Line2D([], [], color="tab:red", lw=2.5, label=f"true |F| = {np.linalg.norm(f_true):.1f} N")]
    for i, (label, est) in enumerate(example["estimators"].items()):
        if est["force"] is None or est["d_c"] is None or est["link"] is None:
            continue
        f = np.asarray(est["force"])[[0, 2]]
        phi_e = np.cumsum(q)[est["link"] - 1]
        point = pts[est["link"] - 1] + est["d_c"] * np.array([np.cos(phi_e), np.sin(phi_e)])
        color = _color(i + 1)
        ax.annotate("", xy=point, xytext=point - scale * f,
                    arrowprops=dict(arrowstyle="-|>", color=color, lw=1.5, ls="--"), zorder=4)
        handles.append(plt.Line2D([], [], color=color, ls="--", label=f"{label}: |F| = {np.linalg.norm(f):.1f} N, d = {est['d_c']:.3f} m"))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(handles=handles, fontsize=7, loc="best")
    fig.tight_layout()
    return _save(fig, path)


def residual_traces(example: dict[str, Any], path: Path, title: str) -> Path:
    """Residual of every estimator with its thresholds, against the true tau_ext, per joint."""
    t = np.asarray(example["t"])
    truth = np.asarray(example["tau_ext"])
    scalar = {k: v for k, v in example["estimators"].items() if len(v["thresholds"]) == 1}
    joint = {k: v for k, v in example["estimators"].items() if len(v["thresholds"]) != 1}
    n_rows = 3 + (1 if scalar else 0)
    fig, axes = plt.subplots(n_rows, 1, figsize=(8, 2.2 * n_rows), sharex=True)
    for j in range(3):
        ax = axes[j]
        ax.plot(t, truth[:, j], color="k", lw=2.2, label="true τ_ext")
        for i, (label, est) in enumerate(joint.items()):
            r = np.asarray(est["residual"])
            ax.plot(t, r[:, j], color=_color(i + 1), lw=1, label=label)
            thr = est["thresholds"][j]
            ax.axhline(thr, color=_color(i + 1), lw=0.6, ls=":")
            ax.axhline(-thr, color=_color(i + 1), lw=0.6, ls=":")
        ax.set_ylabel(f"joint {j + 1} [N·m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="upper left")
    if scalar:
        ax = axes[3]
        for i, (label, est) in enumerate(scalar.items()):
            ax.plot(t, np.asarray(est["residual"])[:, 0], color=_color(len(joint) + i + 1), label=label)
            ax.axhline(est["thresholds"][0], color=_color(len(joint) + i + 1), lw=0.6, ls=":")
            ax.axhline(-est["thresholds"][0], color=_color(len(joint) + i + 1), lw=0.6, ls=":")
        ax.set_ylabel("power [W]")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    imp = example["impact"]
    for ax in axes:
        ax.axvspan(imp["t_start"], imp["t_start"] + imp["duration"], color="tab:red", alpha=0.07)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title + " (dotted: detection thresholds)")
    fig.tight_layout()
    return _save(fig, path)


def error_distributions(records: dict[str, list[dict[str, Any]]], path: Path, title: str) -> Path:
    """Box plots of the force, angle and contact-point errors per estimator."""
    keys = (("force_error_n", "|F| error [N]"), ("angle_error_deg", "α error [°]"), ("d_c_error_m", "d_c error [m]"),
            ("tau_ext_error_nm", "τ_ext error [N·m]"))
    fig, axes = plt.subplots(1, len(keys), figsize=(13, 3.8))
    labels = list(records)
    for ax, (key, name) in zip(axes, keys):
        data, names = [], []
        for label in labels:
            values = []
            for r in records[label]:
                v = r.get(key)
                if isinstance(v, list):
                    values.extend(v)
                elif v is not None:
                    values.append(v)
            if values:
                data.append(values)
                names.append(label)
        if data:
            ax.boxplot(data, showfliers=True, flierprops=dict(ms=3))
            ax.set_xticks(range(1, len(names) + 1), names, rotation=35, ha="right", fontsize=8)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def delay_vs_force(records: dict[str, list[dict[str, Any]]], impacts: list[dict[str, Any]], path: Path, title: str) -> Path:
    """Detection delay against the impact's peak force, per estimator."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for i, (label, recs) in enumerate(records.items()):
        xs, ys = [], []
        for rec, imp in zip(recs, impacts):
            if rec.get("detection_delay_ms") is not None:
                xs.append(imp["magnitude"])
                ys.append(rec["detection_delay_ms"])
        if xs:
            ax.scatter(xs, ys, s=14, color=_color(i + 1), label=label, alpha=0.8)
    ax.set_xlabel("peak force of the impact [N]")
    ax.set_ylabel("detection delay [ms]")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def frequency_responses(responses: dict[str, Any], path: Path) -> Path:
    """|tau_hat / tau_ext| of every linear estimator (joint 1), from the stored frequency responses."""
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    for i, (label, resp) in enumerate(responses.items()):
        hz = np.asarray(resp["frequency_hz"])
        ax_m.semilogx(hz, resp["magnitude_db"][0], color=_color(i + 1), label=label)
        ax_p.semilogx(hz, resp["phase_deg"][0], color=_color(i + 1))
    ax_m.axhline(-3, color="k", lw=0.6, ls=":")
    ax_m.set_ylabel("|τ̂ / τ_ext| [dB], joint 1")
    ax_m.set_ylim(-40, 5)
    ax_p.set_ylabel("phase [°]")
    ax_p.set_xlabel("frequency [Hz]")
    for ax in (ax_m, ax_p):
        ax.grid(alpha=0.3, which="both")
    ax_m.legend(fontsize=8)
    ax_m.set_title("Residual dynamics τ_ext → τ̂ (python-control)")
    fig.tight_layout()
    return _save(fig, path)
