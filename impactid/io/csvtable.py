"""Strict, fast reading of numeric CSV tables (impactid's logs and users' foreign logs).

Two parsers give the same numbers (bit for bit):

* the strict one, line by line: every token must be an ASCII decimal number (``1_2_8.7``, non-ASCII
  digits and hex floats are refused, unlike Python's ``float``); ``nan``/``inf`` parse and are then
  refused as non-finite; every problem is reported as ``file: line L, column 'c': ...``;
* the fast one, for large files: pandas' C parser in chunks written into one preallocated array (about
  10x faster; memory one float per cell plus one chunk).  If it fails or finds anything suspicious
  (a NaN, a width mismatch), the strict parser reads the file again to name the problem.

Files may start with comment lines beginning with ``#``; a comment ``# impactid {json}`` carries the
log's metadata.
"""

from __future__ import annotations

import io
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FAST_PATH_BYTES = 8_000_000
"""Files at least this large are parsed by the fast parser first."""
MAX_COLUMNS = 4096
"""Most columns a table may have."""
MAX_HEADER_BYTES = 1_000_000
"""Longest header line, bytes."""
META_PREFIX = "# impactid "
BOM = b"\xef\xbb\xbf"
"""Start of the metadata comment line."""

_NUMBER = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*", re.ASCII)
_NON_FINITE = re.compile(r"\s*[+-]?(?:nan|inf|infinity)\s*", re.ASCII | re.IGNORECASE)


class TableError(ValueError):
    """A table that cannot be read (one-line message naming the file, line and column)."""


@dataclass(frozen=True)
class Table:
    """A numeric table.

    Attributes
    ----------
    names : list of str or None
        Column names from the header (None for a headerless table).
    values : numpy.ndarray, shape (N, W)
        The numbers, float64.
    meta : dict
        Metadata of a ``# impactid {json}`` comment line (empty when there is none).
    first_line : int
        1-based line number of the first data row (for messages).
    """

    names: list[str] | None
    values: np.ndarray
    meta: dict[str, Any]
    first_line: int


def check_regular_file(path: Path) -> None:
    """Raise TableError unless ``path`` is an existing regular file (a folder or a fifo is named as such)."""
    if not path.exists():
        raise TableError(f"{path}: no such file")
    if path.is_dir():
        raise TableError(f"{path}: is a folder, not a log file")
    if not path.is_file():
        raise TableError(f"{path}: is not a regular file (a pipe or a device?)")


def _column_name(names: list[str] | None, j: int) -> str:
    return repr(names[j]) if names is not None and j < len(names) else str(j)


def _parse_token(token: str) -> float | None:
    if _NUMBER.fullmatch(token) or _NON_FINITE.fullmatch(token):
        return float(token)
    return None


def _split_header(line: str, delimiter: str, source: str) -> list[str]:
    if len(line) > MAX_HEADER_BYTES:
        raise TableError(f"{source}: header line of {len(line)} characters is too long (limit {MAX_HEADER_BYTES})")
    names = [h.strip() for h in line.split(delimiter)]
    if len(names) > MAX_COLUMNS:
        raise TableError(f"{source}: {len(names)} columns, more than the {MAX_COLUMNS} allowed")
    if len(names) == 1 and delimiter == ",":
        for other, label in ((";", "semicolons"), ("\t", "tabs")):
            if other in line:
                raise TableError(f"{source}: the columns are separated by {label}, not commas (impactid logs are "
                                 "comma-separated; for another layout give a column map, --columns MAP.toml)")
    return names


def _read_prologue(fh: Any, source: str) -> tuple[dict[str, Any], int, int]:
    """Skip leading '#' lines; return (metadata, lines skipped, byte offset of the first other line)."""
    meta: dict[str, Any] = {}
    skipped = 0
    offset = len(BOM) if fh.read(len(BOM)) == BOM else 0  # a byte-order mark is not part of the first line
    fh.seek(offset)
    while True:
        line = fh.readline(MAX_HEADER_BYTES + 1)
        if not line.startswith(b"#"):
            fh.seek(offset)
            return meta, skipped, offset
        skipped += 1
        offset += len(line)
        text = line.decode("utf-8", errors="replace").rstrip("\r\n")
        if text.startswith(META_PREFIX):
            try:
                value = json.loads(text[len(META_PREFIX):])
            except (json.JSONDecodeError, RecursionError):
                raise TableError(f"{source}: line {skipped}: the '# impactid' metadata is not valid JSON") from None
            if not isinstance(value, dict):
                raise TableError(f"{source}: line {skipped}: the '# impactid' metadata must be a JSON object")
            meta = value


def read_table(
    path: str | os.PathLike[str], *, delimiter: str = ",", header: bool = True, source: str | None = None,
    fast: bool | None = None,
) -> Table:
    """Read a numeric table strictly (see the module docstring).

    Parameters
    ----------
    path : path-like
        The file.
    delimiter : str
        Column separator (one character).
    header : bool
        Whether the first non-comment line names the columns.
    source : str or None
        Name for messages (default: the path).
    fast : bool or None
        Force (True) or skip (False) the fast parser; default: by file size.

    Raises
    ------
    TableError
        The file cannot be read, or a line is ragged, a token not a number, a value non-finite.
    """
    path = Path(path)
    source = source or str(path)
    check_regular_file(path)
    size = path.stat().st_size
    if size == 0:
        raise TableError(f"{source}: empty file")
    use_fast = size >= FAST_PATH_BYTES if fast is None else fast
    try:
        return _read_fast(path, delimiter, header, source) if use_fast else _read_numpy(path, delimiter, header, source)
    except TableError:
        raise
    except _FastFailed:
        pass  # the strict parser names the problem (or reads what the fast one would not)
    return _read_strict(path, delimiter, header, source)


class _FastFailed(Exception):
    """The fast parser could not vouch for the file."""


def _read_strict(path: Path, delimiter: str, header: bool, source: str) -> Table:
    with open(path, "rb") as fh:
        meta, skipped, _ = _read_prologue(fh, source)
    with open(path, "rb") as raw:
        text_stream = io.TextIOWrapper(raw, encoding="utf-8-sig", errors="strict", newline=None)
        try:
            for _ in range(skipped):
                text_stream.readline()
            return _strict_lines(text_stream, delimiter, header, source, skipped, meta)
        except UnicodeDecodeError as exc:
            raise TableError(f"{source}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _strict_lines(stream: Any, delimiter: str, header: bool, source: str, skipped: int, meta: dict[str, Any]) -> Table:
    names: list[str] | None = None
    line_no = skipped
    first = stream.readline(MAX_HEADER_BYTES + 1)
    line_no += 1
    if not first.strip():
        raise TableError(f"{source}: empty file" if not first else f"{source}: line {line_no} is empty")
    blocks: list[np.ndarray] = []
    rows: list[list[float]] = []
    width: int | None = None
    first_line = line_no
    if header:
        names = _split_header(first.rstrip("\r\n"), delimiter, source)
        width = len(names)
        first_line = line_no + 1
        pending: str | None = None
    else:
        pending = first
    trailing_blank = 0
    while True:
        line = pending if pending is not None else stream.readline()
        if pending is None:
            line_no += 1
        pending = None
        if not line:
            break
        text = line.rstrip("\r\n")
        if not text.strip():
            trailing_blank += 1
            continue
        if trailing_blank:
            raise TableError(f"{source}: line {line_no - 1} is empty (a blank line inside the data)")
        parts = text.split(delimiter)
        if width is None:
            width = len(parts)
            if width > MAX_COLUMNS:
                raise TableError(f"{source}: {width} columns, more than the {MAX_COLUMNS} allowed")
        if len(parts) != width:
            raise TableError(f"{source}: line {line_no} has {len(parts)} values, "
                             f"{'the header has' if header else 'the first row has'} {width} (ragged row)")
        row = []
        for j, token in enumerate(parts):
            value = _parse_token(token)
            if value is None:
                raise TableError(f"{source}: line {line_no}, column {_column_name(names, j)}: "
                                 f"{token.strip()[:40]!r} is not a number")
            if not np.isfinite(value):
                raise TableError(f"{source}: line {line_no}, column {_column_name(names, j)}: non-finite value {token.strip()[:20]!r}")
            row.append(value)
        rows.append(row)
        if len(rows) == 65536:  # bounded memory: Python floats only for one block at a time
            blocks.append(np.array(rows, dtype=float))
            rows = []
    if rows:
        blocks.append(np.array(rows, dtype=float))
    if not blocks:
        raise TableError(f"{source}: a header and no samples" if header else f"{source}: empty file")
    values = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
    return Table(names=names, values=values, meta=meta, first_line=first_line)


def _read_numpy(path: Path, delimiter: str, header: bool, source: str) -> Table:
    """numpy's C parser (as strict about tokens as the strict one), for files below the pandas threshold."""
    with open(path, "rb") as fh:
        meta, skipped, _ = _read_prologue(fh, source)
        raw = fh.read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise _FastFailed from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise _FastFailed
    names = _split_header(lines[0], delimiter, source) if header else None
    body = lines[1:] if header else lines
    if not body or any(not line.strip() for line in body):
        raise _FastFailed
    try:
        values = np.loadtxt(body, delimiter=delimiter, ndmin=2, comments=None, dtype=np.float64)
    except ValueError:
        raise _FastFailed from None
    width = len(names) if names is not None else values.shape[1]
    if values.shape != (len(body), width) or not np.isfinite(values).all():
        raise _FastFailed
    return Table(names=names, values=values, meta=meta, first_line=skipped + (2 if header else 1))


def _count_lines(path: Path) -> int:
    count = 0
    last = b"\n"
    with open(path, "rb") as fh:
        while True:
            block = fh.read(1 << 24)
            if not block:
                break
            count += block.count(b"\n")
            last = block[-1:]
    return count + (last != b"\n")


def _starts_with_bom(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(len(BOM)) == BOM


def _read_fast(path: Path, delimiter: str, header: bool, source: str) -> Table:
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover - pandas is a dependency
        raise _FastFailed from None
    with open(path, "rb") as fh:
        meta, skipped, _ = _read_prologue(fh, source)
        first = fh.readline(MAX_HEADER_BYTES + 1)
    try:
        first_text = first.decode("utf-8").rstrip("\r\n")
    except UnicodeDecodeError:
        raise _FastFailed from None
    names = _split_header(first_text, delimiter, source) if header else None
    width = len(names) if names is not None else len(first_text.split(delimiter))
    n_rows = _count_lines(path) - skipped - (1 if header else 0)
    if n_rows <= 0 or (not header and not skipped and _starts_with_bom(path)):
        raise _FastFailed
    values = np.empty((n_rows, width))
    filled = 0
    try:
        reader = pd.read_csv(
            path, sep=delimiter, header=None, skiprows=skipped + (1 if header else 0), dtype=np.float64,
            engine="c", index_col=False, skip_blank_lines=False, chunksize=1 << 18, na_filter=True,
            names=list(range(width)),
        )
        with reader:
            for chunk in reader:
                block = chunk.to_numpy(dtype=np.float64, copy=False)
                if block.shape[1] != width or filled + block.shape[0] > n_rows or not np.isfinite(block).all():
                    raise _FastFailed
                values[filled:filled + block.shape[0]] = block
                filled += block.shape[0]
    except _FastFailed:
        raise
    except Exception:  # noqa: BLE001 - any parser complaint: let the strict parser name it
        raise _FastFailed from None
    if filled != n_rows:
        raise _FastFailed
    return Table(names=names, values=values, meta=meta, first_line=skipped + (2 if header else 1))
