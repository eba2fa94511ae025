"""The report's figures, drawn from the stored results only (never by simulating).

Every estimator keeps one colour and line style across every figure (:func:`styles`: a 20-colour
palette by benchmark order; the calibrated variant of an estimator keeps its colour, dashed).  Traces
that would crowd are small multiples, one estimator per panel; legends sit outside the data; force
arrows are kept inside their axes.  matplotlib runs on the non-interactive Agg backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402


VARIANT_MARK = " · "
"""What separates an estimator's label from its model variant's suffix."""

DPI = 110


FAMILIES = ("direct", "momentum", "kalman", "energy", "base-wrench", "zurlo", "iskandar")
"""Estimator families, one colour each (a plugin's family is its own id)."""
_FAMILY_COLORS = ("#4c72b0", "#dd8452", "#55a868", "#8172b3", "#c44e52", "#937860", "#da8bc3", "#8c8c8c", "#ccb974",
                  "#64b5cd")
_MARKERS = ("o", "^", "D", "v", "P", "X")


def family(estimator_id: str) -> str:
    """The family of an estimator id: ``momentum-rts`` is a momentum observer, ``base-wrench-rts`` a
    base-wrench pipeline; a plugin is its own family."""
    for name in FAMILIES:
        if estimator_id == name or estimator_id.startswith(name + "-"):
            return name
    return estimator_id


def styles(labels: list[str], ids: dict[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """One colour per estimator family, a marker per variant within it, a solid line for the nominal model
    and a dashed one for the calibrated, the same in every figure.  ``ids`` maps a label to its estimator id
    (default: the label itself)."""
    ids = ids or {}
    families: list[str] = []
    variants: dict[str, list[str]] = {}
    for label in labels:
        base = label.split(VARIANT_MARK)[0]
        fam = family(ids.get(label, base))
        if fam not in families:
            families.append(fam)
        if base not in variants.setdefault(fam, []):
            variants[fam].append(base)
    out = {}
    for label in labels:
        base = label.split(VARIANT_MARK)[0]
        fam = family(ids.get(label, base))
        known = FAMILIES.index(fam) if fam in FAMILIES else len(FAMILIES) + families.index(fam)
        color = _FAMILY_COLORS[known % len(_FAMILY_COLORS)]
        calibrated = VARIANT_MARK in label
        out[label] = {"color": color, "ls": "--" if calibrated else "-", "family": fam,
                      "marker": _MARKERS[variants[fam].index(base) % len(_MARKERS)], "filled": not calibrated}
    return out


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def _joints(q: np.ndarray, lengths: list[float]) -> np.ndarray:
    phi = np.cumsum(q)
    pts = np.zeros((len(lengths) + 1, 2))
    pts[1:, 0] = np.cumsum(np.asarray(lengths) * np.cos(phi))
    pts[1:, 1] = np.cumsum(np.asarray(lengths) * np.sin(phi))
    return pts


def _arrow(ax: Any, tip: np.ndarray, vec: np.ndarray, **kw: Any) -> None:
    ax.annotate("", xy=tip, xytext=tip - vec, arrowprops=dict(arrowstyle="-|>", **kw), zorder=4)


def arm_snapshot(example: dict[str, Any], path: Path, title: str, style: dict[str, dict[str, Any]]) -> Path:
    """The paper's Fig. 3 (planar arm): the arm at the impact's peak, the true force and every estimate."""
    q = np.asarray(example["q_at_peak"])
    lengths = example["lengths"]
    pts = _joints(q, lengths)
    imp = example["impact"]
    contact = np.asarray(example["point_at_peak"])[[0, 2]]
    scale = 0.35 / max(imp["magnitude"], 1.0)  # m per N: the true force draws 0.35 m long
    fig, ax = plt.subplots(figsize=(10, 5.5))
    ax.plot(pts[:, 0], pts[:, 1], "-", color="0.55", lw=9, solid_capstyle="round", zorder=1)
    ax.plot(pts[:-1, 0], pts[:-1, 1], "o", color="0.2", ms=8, zorder=2)
    f_true = np.asarray(example["force_at_peak"])[[0, 2]]
    _arrow(ax, contact, scale * f_true, color="k", lw=2.5)
    handles = [plt.Line2D([], [], color="k", lw=2.5, label=f"true |F| = {np.linalg.norm(f_true):.1f} N")]
    extent = [pts, (contact - scale * f_true)[None]]
    for label, est in example["estimators"].items():
        if est["force"] is None or est["d_c"] is None or est["link"] is None:
            continue
        f = np.asarray(est["force"])[[0, 2]]
        phi_e = np.cumsum(q)[est["link"] - 1]
        point = pts[est["link"] - 1] + est["d_c"] * np.array([np.cos(phi_e), np.sin(phi_e)])
        st = style.get(label, {"color": "C0", "ls": "--"})
        _arrow(ax, point, scale * f, color=st["color"], lw=1.4, ls=st["ls"])
        extent.append((point - scale * f)[None])
        handles.append(plt.Line2D([], [], color=st["color"], ls=st["ls"],
                                  label=f"{label}: |F| = {np.linalg.norm(f):.1f} N, d = {est['d_c']:.3f} m"))
    box = np.vstack(extent)
    pad = 0.1
    ax.set_xlim(box[:, 0].min() - pad, box[:, 0].max() + pad)
    ax.set_ylim(box[:, 1].min() - pad, box[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    fig.tight_layout(rect=(0, 0, 0.62, 1))
    fig.legend(handles=handles, fontsize=7, loc="center left", bbox_to_anchor=(0.62, 0.5))
    return _save(fig, path)


def arm_snapshot_3d(example: dict[str, Any], path: Path, title: str, style: dict[str, dict[str, Any]]) -> Path:
    """An n-DoF arm at the impact's peak in 3-D: the joints, the true point and force, each estimate."""
    joints = np.asarray(example["joints_at_peak"])
    point = np.asarray(example["point_at_peak"])
    force = np.asarray(example["force_at_peak"])
    scale = 0.25 / max(np.linalg.norm(force), 1.0)
    fig = plt.figure(figsize=(11, 6))
    ax = fig.add_subplot(projection="3d")
    chain = np.vstack([np.zeros(3), joints])
    ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], "-o", color="0.5", lw=4, ms=4)
    tail = point - scale * force
    ax.quiver(*tail, *(scale * force), color="k", lw=2.5, arrow_length_ratio=0.2)
    handles = [plt.Line2D([], [], color="k", lw=2.5, label=f"true: link {example['impact']['link']}, "
                                                           f"|F| = {np.linalg.norm(force):.1f} N")]
    for label, est in example["estimators"].items():
        if est.get("point") is None or est.get("force") is None:
            continue
        p, f = np.asarray(est["point"]), np.asarray(est["force"])
        st = style.get(label, {"color": "C0", "ls": "--"})
        ax.quiver(*(p - scale * f), *(scale * f), color=st["color"], lw=1.4, linestyle=st["ls"], arrow_length_ratio=0.2)
        ax.scatter(*p, color=st["color"], s=12)
        err = np.linalg.norm(p - point) * 100
        handles.append(plt.Line2D([], [], color=st["color"], ls=st["ls"],
                                  label=f"{label}: link {est['link']}, |F| = {np.linalg.norm(f):.1f} N, {err:.1f} cm off"))
    pts = np.vstack([chain, tail[None], point[None]])
    center, span = pts.mean(axis=0), max(np.ptp(pts, axis=0).max(), 0.3) / 2 + 0.05
    for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), center):
        set_lim(c - span, c + span)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title)
    fig.subplots_adjust(left=0.0, right=0.6)
    fig.legend(handles=handles, fontsize=7, loc="center left", bbox_to_anchor=(0.6, 0.5))
    return _save(fig, path)


def residual_traces(example: dict[str, Any], path: Path, title: str, style: dict[str, dict[str, Any]]) -> Path:
    """Small multiples: one row per estimator, one column per joint (or the power residual), each panel
    with the true external torque and the estimator's thresholds."""
    t = np.asarray(example["t"])
    truth = np.asarray(example["tau_ext"])
    n = truth.shape[1]
    ests = example["estimators"]
    plain = [label for label in ests if VARIANT_MARK not in label]
    # every estimator once: its nominal variant, or its only one (an estimator run with another model alone)
    rows = [label for label in ests if VARIANT_MARK not in label or label.split(VARIANT_MARK)[0] not in plain] or list(ests)
    cols = min(n, 7)
    width, height = 2.4 * cols + 1, 1.45 * len(rows) + 1
    fig, axes = plt.subplots(len(rows), cols, figsize=(width, height), sharex=True, squeeze=False)
    # a fixed layout in inches (tight_layout over dozens of panels costs seconds a figure): the row labels on the
    # left, the title on top, the time axis below
    fig.subplots_adjust(left=1.0 / width, right=1.0 - 0.15 / width, bottom=0.5 / height, top=1.0 - 0.6 / height,
                        wspace=0.3, hspace=0.25)
    imp = example["impact"]
    for i, label in enumerate(rows):
        est = ests[label]
        r = np.asarray(est["residual"])
        st = style.get(label, {"color": "C0", "ls": "-"})
        for j in range(cols):
            ax = axes[i, j]
            ax.axvspan(imp["t_start"], imp["t_start"] + imp["duration"], color="0.85", alpha=0.6, lw=0)
            if r.shape[1] == 1:
                if j == 0:
                    ax.plot(t, r[:, 0], color=st["color"], lw=1)
                    thr = est["thresholds"][0]
                    ax.axhline(thr, color=st["color"], lw=0.7, ls=":")
                    ax.axhline(-thr, color=st["color"], lw=0.7, ls=":")
                    ax.set_ylabel(f"{label}\n[W]", fontsize=7)
                else:
                    ax.set_visible(False)
                continue
            ax.plot(t, truth[:, j], color="k", lw=1.6)
            ax.plot(t, r[:, j], color=st["color"], lw=1, ls=st["ls"])
            thr = est["thresholds"][j]
            if est.get("baseline") is not None:  # adaptive thresholds: the band about the slow baseline
                centre = np.asarray(est["baseline"])[:, j]
                ax.plot(t, centre + thr, color=st["color"], lw=0.7, ls=":")
                ax.plot(t, centre - thr, color=st["color"], lw=0.7, ls=":")
            else:
                ax.axhline(thr, color=st["color"], lw=0.7, ls=":")
                ax.axhline(-thr, color=st["color"], lw=0.7, ls=":")
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=6)
            ax.yaxis.set_major_locator(MaxNLocator(4))
            if i == 0:
                ax.set_title(f"joint {j + 1} [N·m]", fontsize=8)
            if j == 0:
                ax.set_ylabel(label, fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]", fontsize=7)
    axes[-1, 0].xaxis.set_major_locator(MaxNLocator(4))
    fig.suptitle(title + " (black: true τ_ext; dotted: thresholds; shaded: contact)", fontsize=9)
    return _save(fig, path)


def replay_free(trace: dict[str, Any], thresholds: list[float], path: Path, title: str) -> Path:
    """A real collision-free log: one panel per joint, the residual with the nominal model and with the
    fitted friction, the thresholds, and the held-out second half marked (where the floors are taken)."""
    t = np.asarray(trace["t"])
    nominal = np.asarray(trace["nominal"])
    fitted = None if trace["fitted"] is None else np.asarray(trace["fitted"])
    n = nominal.shape[1]
    cols = 3 if n > 4 else n
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.2 * rows + 0.8), sharex=True, squeeze=False)
    t_half = t[trace["half"]]
    for j in range(rows * cols):
        ax = axes.flat[j]
        if j >= n:
            ax.set_visible(False)
            continue
        ax.axvspan(t_half, t[-1], color="0.92", lw=0)
        ax.plot(t, nominal[:, j], color="0.45", lw=0.9, label="nominal model")
        if fitted is not None:
            ax.plot(t, fitted[:, j], color="C0", lw=1.0, label="nominal + friction fitted on the first half")
        ax.axhline(thresholds[j], color="C3", lw=0.8, ls=":")
        ax.axhline(-thresholds[j], color="C3", lw=0.8, ls=":", label="threshold")
        ax.set_title(f"joint {j + 1} [N·m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s] (log clock)", fontsize=7)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle(title + " (shaded: held-out half)", fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def replay_static(trace: dict[str, Any], path: Path, title: str) -> Path:
    """A real log at rest: per joint, the estimator's residual over the direct static estimate g(q) - tau_m."""
    t = np.asarray(trace["t"])
    r = np.asarray(trace["residual"])
    direct = np.asarray(trace["direct"])
    n = r.shape[1]
    cols = 3 if n > 4 else n
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.2 * rows + 0.8), sharex=True, squeeze=False)
    for j in range(rows * cols):
        ax = axes.flat[j]
        if j >= n:
            ax.set_visible(False)
            continue
        ax.plot(t, direct[:, j], color="k", lw=1.4, label="direct static estimate g(q) − τ_m")
        ax.plot(t, r[:, j], color="C1", lw=0.9, label="estimator's residual")
        ax.set_title(f"joint {j + 1} [N·m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s] (log clock)", fontsize=7)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def error_dots(metrics: dict[str, dict[str, Any]], path: Path, title: str, style: dict[str, dict[str, Any]],
               planar: bool = True, bands: dict[str, float] | None = None) -> Path:
    """Errors at a glance: per estimator (rows, sorted) one dot with its 95 % interval per error, and the
    paper's like-for-like band as a vertical line where the paper gives one.

    Planar arm: |mean| + 1.96 sigma (the paper's figure) of |F|, α, d_c and the worst joint's τ_ext; 3-D:
    the median (and p95, a cross) of |F| error, direction error and point error.
    """
    bands = bands or {}
    if planar:
        keys = (("force_error_n", "|F| [N], |mean| + 1.96σ"), ("angle_error_deg", "α [°], |mean| + 1.96σ"),
                ("d_c_error_m", "d_c [m], |mean| + 1.96σ"), ("tau_ext_error_nm", "τ_ext [N·m], worst joint"))
    else:
        keys = (("force_error_abs_pct", "|F| error [%]"), ("direction_error_deg", "direction error [°]"),
                ("point_error_m", "point error [cm]"))
    labels = [k for k, m in metrics.items() if not m.get("failed") and not m.get("structure_match")]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.3 * len(keys) + 1.5, 0.34 * max(len(labels), 4) + 1.6))
    for ax, (key, name) in zip(np.atleast_1d(axes), keys):
        rows = []
        for label in labels:
            m = metrics[label].get(key)
            if isinstance(m, list):
                m = max((x for x in m if x.get("paper_score") is not None), key=lambda x: x["paper_score"], default=None)
            if not m or not m.get("n"):
                continue
            if planar:
                value, (lo, hi) = m["paper_score"], m["paper_score_ci95"]
                extra = None
            else:
                scale = 100.0 if key == "point_error_m" else 1.0
                value, (lo, hi), extra = (scale * m["median"], [scale * x for x in m["median_ci95"]], scale * m["p95"])
            rows.append((value, lo, hi, extra, label))
        rows.sort()
        for y, (value, lo, hi, extra, label) in enumerate(rows):
            st = style.get(label, {"color": "C0", "marker": "o", "filled": True})
            ax.errorbar([value], [y], xerr=[[value - lo], [hi - value]], fmt=st["marker"], color=st["color"],
                        mfc=st["color"] if st.get("filled", True) else "white", ms=6, capsize=2, lw=1)
            if extra is not None:
                ax.plot([extra], [y], "x", color=st["color"], ms=5)
        ax.set_yticks(range(len(rows)), [r[4] for r in rows], fontsize=7)
        if key in bands:
            ax.axvline(bands[key], color="k", ls=":", lw=1.2)
            ax.text(bands[key], -0.6, " paper", fontsize=7, va="bottom")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3, axis="x")
        ax.set_xlim(left=0)
    note = "dot: estimate with its 95 % bootstrap interval" + ("" if planar else "; ×: p95") + \
        ("; dotted: the paper's ideal-sensor figure" if bands else "") + "; hollow: calibrated model"
    fig.suptitle(f"{title} ({note})", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def delay_ecdf(records: dict[str, list[dict[str, Any]]], path: Path, title: str, style: dict[str, dict[str, Any]]) -> Path:
    """Detection delay as empirical distributions over *all* impacts: each curve rises to the share detected
    (misses never count as detected, whatever the delay), so a late curve and a low plateau both show."""
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for label, recs in records.items():
        if not recs:
            continue
        delays = np.sort([r["detection_delay_ms"] for r in recs if r.get("detection_delay_ms") is not None])
        share = np.arange(1, delays.size + 1) / len(recs)
        st = style.get(label, {"color": "C0", "ls": "-"})
        missed = len(recs) - delays.size
        ax.step(np.concatenate([[0.0], delays]), np.concatenate([[0.0], share]), where="post", color=st["color"],
                ls=st["ls"], lw=1.4, label=f"{label} ({missed} of {len(recs)} missed)")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("detection delay [ms]")
    ax.set_ylabel("share of all impacts detected")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    handles, texts = ax.get_legend_handles_labels()
    ax.legend(handles, texts, fontsize=7, loc="upper left", ncol=1 + len(texts) // 9, frameon=False)
    fig.tight_layout()
    return _save(fig, path)


def detectability_map(data: dict[str, Any], path: Path, title: str, style: dict[str, dict[str, Any]]) -> Path:
    """The robot at its home pose, each link coloured by the force detected there with 95 % probability (one
    panel per estimator; dark grey: not detected with 95 % at any force; light grey: no impact on that link)."""
    import matplotlib.colors as mcolors

    segments = np.asarray(data["links_home"], dtype=float)  # (n, 2, 3)
    labels = list(data["estimators"])
    values = [x for lab in labels for x in data["estimators"][lab].values() if x is not None]
    norm = mcolors.LogNorm(vmin=max(min(values, default=1.0), 1.0), vmax=max(max(values, default=10.0), 10.0))
    cmap = plt.get_cmap("viridis")
    planar = bool(data.get("planar"))
    fig = plt.figure(figsize=(3.6 * len(labels) + 1.2, 3.8))
    lo, hi = segments.reshape(-1, 3).min(axis=0), segments.reshape(-1, 3).max(axis=0)
    for i, label in enumerate(labels):
        ax = fig.add_subplot(1, len(labels), i + 1) if planar else fig.add_subplot(1, len(labels), i + 1, projection="3d")
        forces = data["estimators"][label]
        for link, (a, b) in enumerate(segments, start=1):
            f = forces.get(str(link))
            drawn = str(link) in forces
            color = "0.85" if not drawn else ("0.45" if f is None else cmap(norm(f)))
            text = "" if not drawn else ("never" if f is None else f"{f:.0f} N")
            mid = 0.5 * (a + b)
            if planar:
                ax.plot([a[0], b[0]], [a[2], b[2]], color=color, lw=7, solid_capstyle="round")
                ax.text(mid[0], mid[2] + 0.06, text, fontsize=7, ha="center")
            else:
                ax.plot([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], color=color, lw=6)
                if text:
                    ax.text(mid[0], mid[1], mid[2], f"{link}: {text}", fontsize=6)
        ax.set_title(label, fontsize=9)
        if planar:
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("z [m]")
        else:
            ax.set_box_aspect(tuple(np.maximum(hi - lo, 0.05)))
            ax.set_xlabel("x", fontsize=7)
            ax.set_ylabel("y", fontsize=7)
            ax.set_zlabel("z", fontsize=7)
            ax.tick_params(labelsize=6)
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(mappable, ax=fig.axes, shrink=0.8, label="force detected with 95 % probability [N]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def anchor_traces(anchor: dict[str, Any], path: Path, title: str) -> Path:
    """The real robot's and the simulated plant's residual per joint (nominal model), side by side in time."""
    real, sim = anchor["real"], anchor["simulated"]
    n = len(anchor["ratio"])
    fig, axes = plt.subplots(n, 1, figsize=(10, 1.3 * n + 1), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        if "residual" in real:
            ax.plot(real["t"], np.asarray(real["residual"])[:, j], color="k", lw=0.9, label="real")
        ax.plot(sim["t"], np.asarray(sim["residual"])[:, j], color="#dd8452", lw=0.9, label="simulated")
        ax.axhline(real["floor_p95_nm"][j], color="k", ls=":", lw=0.8)
        ax.axhline(-real["floor_p95_nm"][j], color="k", ls=":", lw=0.8)
        ax.set_ylabel(f"r{j + 1} [N·m]", fontsize=8)
        ax.grid(alpha=0.3)
        ax.text(1.0, 1.0, f"p95 ratio {anchor['ratio'][j]:.2f}", transform=ax.transAxes, fontsize=7, ha="right", va="top")
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="upper left", ncol=2)
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle(title + " (dotted: the real floor's p95)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def error_vs_link(metrics: dict[str, dict[str, Any]], path: Path, title: str, style: dict[str, dict[str, Any]]) -> Path:
    """Per link: isolation rate among observable contacts, and the median point error where claimed."""
    fig, (ax_i, ax_p) = plt.subplots(1, 2, figsize=(14, 4.2))
    labels = [k for k, m in metrics.items() if m.get("per_link")]
    width = 0.8 / max(len(labels), 1)
    for i, label in enumerate(labels):
        per = metrics[label]["per_link"]
        links = sorted(int(k) for k in per)
        st = style.get(label, {"color": "C0"})
        iso = [per[str(k)]["isolation_observable"]["rate"] or 0.0 for k in links]
        err = [100 * (per[str(k)]["point_error_m"]["median"] or np.nan) if per[str(k)]["point_error_m"]["n"] else np.nan
               for k in links]
        x = np.asarray(links) + (i - (len(labels) - 1) / 2) * width
        ax_i.bar(x, iso, width=width, color=st["color"], label=label)
        ax_p.bar(x, err, width=width, color=st["color"])
    ax_i.set_ylim(0, 1.05)
    ax_i.set_xlabel("link")
    ax_i.set_ylabel("isolation (observable contacts)")
    ax_p.set_xlabel("link")
    ax_p.set_ylabel("point error median where claimed [cm]")
    for ax in (ax_i, ax_p):
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 0.82, 1))
    fig.legend(*ax_i.get_legend_handles_labels(), fontsize=7, loc="center left", bbox_to_anchor=(0.82, 0.5))
    return _save(fig, path)


def frequency_responses(responses: dict[str, Any], path: Path, style: dict[str, dict[str, Any]]) -> Path:
    """|tau_hat / tau_ext| and phase of every linear estimator (joint 1).  Equal responses (the momentum
    observer and the base-wrench pipeline share theirs) stay visible: each curve has its own dash
    pattern and markers, drawn thinner the later it comes."""
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(8.5, 5.6), sharex=True)
    dashes = [(None, None), (6, 2), (2, 2), (8, 2, 2, 2), (1, 1), (4, 4), (10, 3)]
    markers = ["o", "s", "^", "D", "v", "P", "X"]
    labels = list(responses)
    for i, label in enumerate(labels):
        resp = responses[label]
        hz = np.asarray(resp["frequency_hz"])
        st = style.get(label, {"color": "C0"})
        kw = dict(color=st["color"], lw=2.6 - 1.6 * i / max(len(labels) - 1, 1), marker=markers[i % len(markers)],
                  markevery=(i * 3, 17), ms=4, label=label)
        line_m, = ax_m.semilogx(hz, resp["magnitude_db"][0], **kw)
        line_p, = ax_p.semilogx(hz, resp["phase_deg"][0], **kw)
        if dashes[i % len(dashes)][0] is not None:
            line_m.set_dashes(dashes[i % len(dashes)])
            line_p.set_dashes(dashes[i % len(dashes)])
    ax_m.axhline(-3, color="k", lw=0.6, ls=":")
    ax_m.set_ylabel("|τ̂ / τ_ext| [dB], joint 1")
    ax_m.set_ylim(-40, 5)
    ax_p.set_ylabel("phase [°]")
    ax_p.set_xlabel("frequency [Hz]")
    for ax in (ax_m, ax_p):
        ax.grid(alpha=0.3)
    ax_m.set_title("Residual dynamics τ_ext → τ̂ (dotted: −3 dB)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.78, 1))
    fig.legend(*ax_m.get_legend_handles_labels(), fontsize=8, loc="center left", bbox_to_anchor=(0.78, 0.5))
    return _save(fig, path)
