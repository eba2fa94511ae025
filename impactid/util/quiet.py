"""Silencing native code: what a C++ library (urdfdom inside Pinocchio, Bullet) prints on the process's own
standard output and error bypasses Python, so it is redirected at the file-descriptor level around the call.
impactid's own message (one line naming the input) is the only thing the user sees."""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator


@contextlib.contextmanager
def native_output_silenced(fds: tuple[int, ...] = (1, 2)) -> Iterator[None]:
    """Redirect the file descriptors ``fds`` (stdout, stderr) to /dev/null for the duration of the block.

    Python's own streams are flushed first, so nothing already written is lost; keep the block to the
    native call itself (anything Python prints inside it is discarded too).
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    saved: list[tuple[int, int]] = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    try:
        for fd in fds:
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(devnull, fd)
            except OSError:
                continue
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
