"""Hostile input, round 3: a fuzzer over column maps and URDFs (the surfaces added last round).

Whatever the mutation, a column map parses or is one ColumnMapError line naming its file; through the command
line ``impactid`` answers exit 0 or exit 2 with one line on stderr (nothing else, not even what a C++ parser
prints on the process's own stderr), never a traceback, and writes nothing beside its inputs.  The examples are
seeded (``derandomize``): CI runs the same 380 inputs every time (140 map texts parsed, 100 maps through
``identify``, 140 URDFs through ``identify --robot``).

The helpers mirror ``tests/test_hostile.py`` (its profile is being reworked separately; the two are to be
reconciled there).
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from impactid.cli import main
from impactid.io.columnmap import ColumnMapError, parse_column_map
from impactid.io.log import Log

from conftest import simulated
from test_hostile import mutate_text
from test_hostile import mutations as text_mutations
from urdfs import chain_urdf


def fuzz(n: int) -> settings:
    """Seeded settings for n examples."""
    return settings(max_examples=n, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck), database=None)


TOKENS = ["nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "-0", "-1", "1_0", "", ",", "\n", "\t", "#", "=",
          '"', "'", "[", "]", "{", "}", "é", "\x00", "\ufeff", "true", "null", "9" * 40, "../../x", "/etc/passwd",
          "rad", "deg", "deg/s", "ms", "mA", "N*mm", "current", "torque", "time", "q1", "0 0 0", "nan 1 0", "1 2",
          "${x}", "package://", "file://", "<", ">", "/>", "&amp;", "&x;", "<!--", "]]>"]


def mutations() -> st.SearchStrategy:
    """The CSV fuzzer's edits, with this file's tokens (column maps and URDFs)."""
    return text_mutations(TOKENS)


@contextlib.contextmanager
def captured_fds():
    """Capture file descriptors 1 and 2 (what native code prints) as well as Python's streams."""
    out, err = io.StringIO(), io.StringIO()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as fd_out, tempfile.TemporaryFile(mode="w+b") as fd_err:
        os.dup2(fd_out.fileno(), 1)
        os.dup2(fd_err.fileno(), 2)
        box = {}
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                yield box
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            fd_out.seek(0)
            fd_err.seek(0)
            box["out"] = out.getvalue() + fd_out.read().decode(errors="replace")
            box["err"] = err.getvalue() + fd_err.read().decode(errors="replace")


def run(*args: str) -> tuple[int, str, str]:
    """The CLI in-process: (exit code, stdout, stderr), file descriptors included."""
    with captured_fds() as box:
        try:
            code = main(list(args))
        except SystemExit as exc:
            code = exc.code
    return code, box["out"], box["err"]


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def assert_contract(code, out, err) -> None:
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and out == "", (out, err)
        assert err.startswith("impactid: error: "), err
    else:
        assert err == "", err


# ---------------------------------------------------------------------------------- column maps
MAP = '''robot = "planar3"
[csv]
delimiter = ","
header = true
skip_rows = 0
[time]
column = "time"
unit = "s"
[position]
columns = ["p0", "p1", 3]
unit = "rad"
[velocity]
columns = [4, "v1", "v2"]
unit = "rad/s"
[torque]
from = "current"
columns = ["i0", "i1", "i2"]
unit = "A"
constant = [10.0, 10.0, 10.0]
sign = [1, 1, 1]
'''

HEADER = ["time", "p0", "p1", "p2", "v0", "v1", "v2", "i0", "i1", "i2"]


def _foreign_csv_text() -> str:
    log = simulated(3).slice(0, 600)
    rows = np.column_stack([log.t, log.q, log.qd, log.tau_m / 10.0])
    return ",".join(HEADER) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"


FOREIGN = _foreign_csv_text()

VALUES = ['"rad"', '"deg"', '"s"', '"ms"', '"A"', '"mA"', '"N*m"', '"current"', '"torque"', '["rad"]', "{x = 1}",
          "1", "-1", "0", "1e308", "nan", "inf", "true", '""', '"time"', '"p0"', "[]", "[1, 2]", '[1, "p1", 3]',
          "[10.0, 10.0]", "[0.0, 1.0, 1.0]", "[1, -1, 2]", '[[1], [2], [3]]', '{}', '"\\u0000"', '"/"', "99999"]
KEYS = [("robot", None), ("delimiter", "csv"), ("header", "csv"), ("skip_rows", "csv"), ("column", "time"),
        ("unit", "time"), ("columns", "position"), ("unit", "position"), ("columns", "velocity"), ("unit", "velocity"),
        ("from", "torque"), ("columns", "torque"), ("unit", "torque"), ("constant", "torque"), ("sign", "torque"),
        ("topic", "ros"), ("joints", "ros"), ("extra", "torque"), ("colour", None)]


def map_edits() -> st.SearchStrategy:
    """Set a key of a table (or the top level) to a hostile TOML value, or drop it."""
    return st.lists(st.tuples(st.sampled_from(KEYS), st.sampled_from(VALUES + [None])), min_size=1, max_size=3)


def edit_map(text: str, edits: list) -> str:
    lines = text.split("\n")
    for (key, table), value in edits:
        section = None
        done = False
        for i, line in enumerate(lines):
            if line.startswith("["):
                section = line.strip("[] ")
                continue
            if section == table and line.split("=")[0].strip() == key:
                lines[i] = "" if value is None else f"{key} = {value}"
                done = True
                break
        if not done and value is not None:
            if table is None:
                lines.insert(0, f"{key} = {value}")
            elif f"[{table}]" in lines:
                lines.insert(lines.index(f"[{table}]") + 1, f"{key} = {value}")
            else:
                lines += [f"[{table}]", f"{key} = {value}"]
    return "\n".join(lines)


@fuzz(140)
@given(st.one_of(mutations().map(lambda e: ("text", e)), map_edits().map(lambda e: ("keys", e))))
def test_mutated_column_maps_parse_or_are_one_line(edit):
    kind, edits = edit
    text = mutate_text(MAP, edits) if kind == "text" else edit_map(MAP, edits)
    try:
        cmap = parse_column_map(text, "map.toml")
    except ColumnMapError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith("map.toml: "), message
        return
    n = cmap.n_joints
    assert n is None or (len(cmap.velocity) in (0, n) and len(cmap.torque) in (0, n))
    assert cmap.torque_scale is None or np.all(np.isfinite(cmap.torque_scale))


@fuzz(100)
@given(st.one_of(mutations().map(lambda e: ("text", e)), map_edits().map(lambda e: ("keys", e))))
def test_mutated_column_maps_through_identify_keep_the_contract(edit):
    kind, edits = edit
    text = mutate_text(MAP, edits) if kind == "text" else edit_map(MAP, edits)
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        log, cmap = root / "log.csv", root / "map.toml"
        log.write_text(FOREIGN)
        cmap.write_text(text, encoding="utf-8", errors="surrogatepass")
        before = tree(root)
        code, out, err = run("identify", str(log), "--columns", str(cmap), "--robot", "planar3",
                             "--threshold-window", "0.3")
        assert_contract(code, out, err)
        if code == 2:
            assert "map.toml" in err or "log.csv" in err, err
        assert tree(root) == before


# -------------------------------------------------------------------------------------------- URDFs
BASE_URDF = chain_urdf(3)
ATTRIBUTES = ["xyz", "rpy", "value", "ixx", "iyy", "izz", "ixy", "lower", "upper", "effort", "velocity", "type", "name",
              "link", "radius", "length", "size", "filename", "scale"]
URDF_VALUES = ["nan", "inf", "-1", "0", "0 0 0", "1 2", "1 2 3 4", "nan 1 0", "1e308", "", "a b c", "revolute",
               "prismatic", "continuous", "fixed", "floating", "planar", "hinge", "l1", "l2", "base", "nope",
               "/etc/passwd", "../../../../etc/passwd", "file:///etc/passwd", "package://nowhere/x.stl",
               "package://chain/meshes/x.stl", "meshes/x.stl", "x.txt", "${len}", "$(find pkg)", "j1", "j2"]
ELEMENTS = ["joint", "link", "inertial", "mass", "inertia", "origin", "axis", "limit", "collision", "geometry",
            "cylinder", "parent", "child"]


def urdf_edits() -> st.SearchStrategy:
    """XML-level edits: set an attribute of the k-th element with it, drop or duplicate the k-th element of a tag,
    turn a collision shape into a mesh, add a xacro namespace."""
    set_attr = st.tuples(st.just("set"), st.sampled_from(ATTRIBUTES), st.integers(0, 12), st.sampled_from(URDF_VALUES))
    drop = st.tuples(st.just("drop"), st.sampled_from(ELEMENTS), st.integers(0, 6), st.just(""))
    dup = st.tuples(st.just("dup"), st.sampled_from(ELEMENTS), st.integers(0, 6), st.just(""))
    mesh = st.tuples(st.just("mesh"), st.just("cylinder"), st.integers(0, 3), st.sampled_from(URDF_VALUES))
    xacro = st.tuples(st.just("xacro"), st.just("robot"), st.just(0), st.just(""))
    return st.lists(st.one_of(set_attr, drop, dup, mesh, xacro), min_size=1, max_size=3)


def edit_urdf(text: str, edits: list) -> str:
    import re

    for op, name, k, value in edits:
        if op == "set":
            hits = list(re.finditer(rf'\b{name}="[^"]*"', text))
            if hits:
                hit = hits[k % len(hits)]
                text = text[:hit.start()] + f'{name}="{value}"' + text[hit.end():]
        elif op in ("drop", "dup"):
            hits = list(re.finditer(rf"<{name}\b[^>]*?(/>|>.*?</{name}>)", text, flags=re.S))
            if hits:
                hit = hits[k % len(hits)]
                piece = hit.group(0)
                text = text[:hit.start()] + ("" if op == "drop" else piece + "\n" + piece) + text[hit.end():]
        elif op == "mesh":
            hits = list(re.finditer(r"<cylinder [^>]*/>", text))
            if hits:
                hit = hits[k % len(hits)]
                text = text[:hit.start()] + f'<mesh filename="{value}"/>' + text[hit.end():]
        else:
            text = text.replace('<robot name="chain">', '<robot name="chain" xmlns:xacro="http://www.ros.org/wiki/xacro">')
    return text


def _quiet_log_text() -> str:
    n = 60
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log.csv"
        Log(t=np.arange(n) * 1e-3, q=np.zeros((n, 3)), qd=np.zeros((n, 3)), tau_m=np.zeros((n, 3))).save(path)
        return path.read_text()


QUIET_LOG = _quiet_log_text()


def _box_stl() -> bytes:
    import trimesh

    return trimesh.creation.box(extents=[0.05, 0.05, 0.3]).export(file_type="stl")


BOX_STL = _box_stl()


@fuzz(140)
@given(st.one_of(mutations().map(lambda e: ("text", e)), urdf_edits().map(lambda e: ("xml", e))))
def test_mutated_urdfs_through_identify_keep_the_contract_and_native_parsers_stay_silent(edit):
    kind, edits = edit
    text = mutate_text(BASE_URDF, edits) if kind == "text" else edit_urdf(BASE_URDF, edits)
    with tempfile.TemporaryDirectory() as d:
        root = Path(d) / "chain"
        (root / "urdf").mkdir(parents=True)
        (root / "meshes").mkdir()
        (root / "meshes" / "x.stl").write_bytes(BOX_STL)
        (root / "package.xml").write_text("<package><name>chain</name></package>")
        urdf, log = root / "urdf" / "robot.urdf", root / "log.csv"
        urdf.write_text(text, encoding="utf-8", errors="surrogatepass")
        log.write_text(QUIET_LOG)
        before = tree(root)
        code, out, err = run("identify", str(log), "--robot", str(urdf), "--threshold-window", "0.02")
        assert_contract(code, out, err)
        if code == 2:
            assert "robot.urdf" in err or "log.csv" in err, err
        assert tree(root) == before
