"""The Panda anchor's real figures: the nominal model's momentum-observer floor on a real Panda log.

The exciting trajectory of Gaz et al.'s repository (github.com/marcocognetti/FrankaEmikaPandaDynModel,
GPL-3: the data is read, never redistributed) is four whitespace-separated files of 7 values per sample:
``exciting_traj_time.txt``, ``exciting_traj_positions.txt``, ``exciting_traj_velocity.txt`` and
``exciting_traj_torques.txt`` (measured joint torques).  This tool reads them as impactid reads any real
log (resampled onto its 1 ms clock, drops interpolated), runs the momentum observer (K = 100 /s) with
example-robot-data's Panda model, and prints the p95 of |r| per joint over 0.5-10 s: the figures of
``impactid.comparison.anchors.PANDA_REAL_FLOOR_P95``.

Usage: ``python tools/anchor_panda.py DIR`` (the ``rbt_log`` folder of the trajectory).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def main(argv: list[str]) -> int:
    from impactid.estimators import make
    from impactid.io.log import Log
    from impactid.model import nominal_model

    if not argv:
        print(__doc__)
        return 2
    folder = Path(argv[0])
    read = lambda name: np.loadtxt(folder / f"exciting_traj_{name}.txt")  # noqa: E731
    t = read("time")
    q, qd, tau = (read(name).reshape(-1, 7) for name in ("positions", "velocity", "torques"))
    raw = Log(t=t, q=q, qd=qd, tau_m=tau, meta={"robot": "panda"})
    log = raw.resampled()
    model = nominal_model("panda")
    r = make("momentum").reset(model, log.dt).run(log.readonly())
    rel = log.t - log.t[0]
    window = (rel >= 0.5) & (rel < 10.0)
    floor = np.percentile(np.abs(r[window]), 95, axis=0)
    print(f"{raw.n_samples} samples, jitter {100 * raw.jitter:.0f} %, {raw.drops[0]} drops (longest "
          f"{1e3 * raw.drops[1]:.1f} ms); resampled to {log.n_samples}")
    print("nominal floor p95 over 0.5-10 s [N m]: " + " / ".join(f"{x:.2f}" for x in floor))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
