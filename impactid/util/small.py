"""Small-array helpers without numpy's per-call overhead.

``np.cross`` and ``np.median`` are written in Python around several array operations: on the few-row arrays of
one event's window (tens of rows, three columns) each call costs tens of microseconds, more than the arithmetic.
These give the same numbers (the tests hold them bit for bit to numpy's) for finite inputs.
"""

from __future__ import annotations

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` of vectors along the last axis, both (..., 3) (broadcast)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def median0(x: np.ndarray) -> np.ndarray | float:
    """``np.median(x, axis=0)`` of a finite (R, ...) array (R >= 1): the middle of the sorted rows, or the mean of
    the middle two."""
    s = np.sort(x, axis=0)
    mid = s.shape[0] // 2
    if s.shape[0] % 2:
        return s[mid]
    return (s[mid - 1] + s[mid]) / 2.0
