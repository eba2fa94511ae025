"""Small signal-processing helpers on numpy alone (importing scipy.signal costs half a second).

:func:`first_order` is the recursion every observer here ends with, y[k] = a y[k-1] + b x[k], computed
in blocks: within a block of L samples, y[s + i] = a^(i+1) y[s-1] + b a^i sum_{j<=i} a^-j x[s+j], a
cumulative sum.  With L = 64 and a = e^(-K dt) the largest factor a^-L stays below e^(K dt L) (e^6.4 for
K = 100 /s at 1 kHz), so the result equals ``scipy.signal.lfilter([b], [1, -a], x, axis=0)`` to about
1e-14 relative (tests), at numpy speed.
"""

from __future__ import annotations

import numpy as np

BLOCK = 64


def first_order(x: np.ndarray, pole: np.ndarray | float, gain: np.ndarray | float,
                out: np.ndarray | None = None) -> np.ndarray:
    """y[k] = pole y[k-1] + gain x[k] down each column of ``x`` (N, m), from y[-1] = 0.

    Parameters
    ----------
    x : numpy.ndarray, shape (N, m)
    pole, gain : float or numpy.ndarray of shape (m,)
        Per column; 0 < pole < 1.
    out : numpy.ndarray or None
        Where to write y (may be ``x`` itself: the blocks are read before they are written).
    """
    x = np.asarray(x, dtype=float)
    n, m = x.shape
    pole = np.broadcast_to(np.asarray(pole, dtype=float), (m,))
    gain = np.broadcast_to(np.asarray(gain, dtype=float), (m,))
    out = np.empty_like(x) if out is None else out
    if n == 0:
        return out
    if np.any(pole <= 0) or np.any(pole >= 1):
        raise ValueError(f"first_order: poles must be in (0, 1), got {pole.tolist()}")
    # a^-L must stay far from overflow: L (-ln a) <= 50
    block = int(max(1, min(BLOCK, n, np.floor(50.0 / float(np.max(-np.log(pole)))))))
    i = np.arange(block, dtype=float)[:, None]
    up = pole[None, :] ** i            # a^i
    down = pole[None, :] ** -i         # a^-i
    carry_gain = up * pole[None, :]    # a^(i+1)
    state = np.zeros(m)
    for start in range(0, n, block):
        stop = min(start + block, n)
        length = stop - start
        partial = np.cumsum(x[start:stop] * down[:length], axis=0)
        y = gain * up[:length] * partial + carry_gain[:length] * state
        out[start:stop] = y
        state = y[-1]
    return out
