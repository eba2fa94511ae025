"""Hostile input: a fuzzer over mutated CSV, NPZ, JSON and TOML inputs of the command line.

Whatever the mutation, ``impactid`` answers with exit 0 (and strict JSON on stdout) or exit 2 (and one line on
stderr that names the input: the file or the flag), never a traceback, and writes nothing outside the folder it
was given.

Most mutations change *values* and keep the file readable (a scaled or frozen column, a spike, a gap or a
repeated row in the clock, jitter, a cut, a perturbed model parameter, a changed benchmark key), so they reach
the analysis -- the estimator and the shared stage on a log that holds an impact -- where the bugs that parsing
cannot catch live; the rest are byte-level mutations of the text.  Every fuzzer counts what its inputs reached
and fails if fewer than half reached the analysis (the fixed profile exactly; the randomized one when
significantly fewer did); the mix is printed with ``-s``.

Two profiles run every fuzzer, both in CI: ``fixed`` replays the same seeded examples every time
(``derandomize``); ``random`` draws new ones from the seed in ``$IMPACTID_FUZZ_SEED`` (a fresh seed when it is
unset), printed with any failure so that ``IMPACTID_FUZZ_SEED=<seed> pytest tests/test_hostile.py`` replays it.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import secrets
import tempfile
import tomllib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed as hypothesis_seed, settings
from hypothesis import strategies as st

from impactid.cli import main
from impactid.comparison.scenarios import ConfigError, parse_config

from conftest import simulated

FUZZ_SEED_ENV = "IMPACTID_FUZZ_SEED"
MIN_ANALYSED = 0.5
"""Share of a fuzzer's inputs that must reach the analysis."""


# ------------------------------------------------------------------------------------------ profiles
@dataclass(frozen=True)
class Profile:
    """How a fuzzer draws its examples: ``seed`` None replays the fixed (derandomized) set."""

    name: str
    seed: int | None

    def run(self, n: int, strategy: st.SearchStrategy, body: Callable[[Any], None]) -> None:
        """Run ``body`` on ``n`` examples of ``strategy``; a failure of the random profile names its seed."""
        fixed = self.seed is None
        test = settings(max_examples=n, deadline=None, derandomize=fixed, database=None,
                        suppress_health_check=list(HealthCheck))(given(strategy)(body))
        if not fixed:
            test = hypothesis_seed(self.seed)(test)
        try:
            test()
        except BaseException as exc:
            if not fixed:
                exc.add_note(f"randomized fuzz profile: replay with {FUZZ_SEED_ENV}={self.seed}")
            raise

    def mix(self, n: int, kinds: dict[str, tuple[int, st.SearchStrategy]], body: Callable[[str, Any], None]) -> None:
        """``n`` examples split between ``kinds`` ({kind: (weight, strategy)}) by weight, each kind its own
        run (hypothesis is a bug finder, not a sampler: inside one strategy it would not keep the weights)."""
        total = sum(w for w, _ in kinds.values())
        scale = 1.0 if self.seed is None else 0.5  # the randomized profile adds new examples every run
        if self.seed is not None:
            print(f"randomized fuzz profile: {FUZZ_SEED_ENV}={self.seed}")
        for kind, (weight, strategy) in kinds.items():
            self.run(max(10, round(scale * n * weight / total)), strategy, _bound(body, kind))


def _bound(body: Callable[[str, Any], None], kind: str) -> Callable[[Any], None]:
    def case(edits: Any) -> None:
        body(kind, edits)

    case.__name__ = f"{kind}_mutations"
    return case


@pytest.fixture(params=["fixed", "random"])
def profile(request) -> Profile:
    """The fixed profile, then the randomized one (seed from $IMPACTID_FUZZ_SEED, else a fresh one)."""
    if request.param == "fixed":
        return Profile("fixed", None)
    text = os.environ.get(FUZZ_SEED_ENV, "").strip()
    return Profile("random", int(text) if text else secrets.randbits(32))


# --------------------------------------------------------------------------------------- the contract
def run(*args: str) -> tuple[int, str, str]:
    """The CLI in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def strict_json(text: str):
    def refuse(name):
        raise AssertionError(f"non-JSON constant {name} on stdout")

    return json.loads(text, parse_constant=refuse)


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def assert_contract(code, out, err, *, json_out: bool, names: tuple[str, ...]) -> None:
    """Exit 0 with clean output, or exit 2 with one line on stderr that names one of ``names`` (the input
    files and flags of the command)."""
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and out == "", err
        assert any(name in err for name in names), f"the message names none of {names}: {err}"
    else:
        assert err == "", err
        if json_out:
            strict_json(out)


class Mix:
    """What a fuzzer's inputs reached: read (the log parsed), analysed (the estimator and the stage ran), with
    an impact (the analysed log's truth holds a contact), identified (an event got a force and a point)."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()

    @contextlib.contextmanager
    def watching(self):
        """Count, while inside, every log read and every analysis of the identify command."""
        import impactid.api as api
        import impactid.identification as identification

        read, analyse = api.read_log, identification.identify_log

        def read_log(*args, **kwargs):
            log = read(*args, **kwargs)
            self.counts["read"] += 1
            return log

        def identify_log(log, *args, **kwargs):
            self.counts["analysed"] += 1
            if log.contact_link is not None and np.any(log.contact_link > 0):
                self.counts["analysed with an impact"] += 1
            result = analyse(log, *args, **kwargs)
            if any(e.status == "identified" for e in result.collisions):
                self.counts["identified"] += 1
            return result

        with mock.patch.object(api, "read_log", read_log), mock.patch.object(identification, "identify_log", identify_log):
            yield

    def check(self, what: str, profile: Profile, key: str = "analysed") -> None:
        """At least :data:`MIN_ANALYSED` of the inputs reached the analysis: exactly so for the fixed profile;
        for the randomized one (a fresh draw every run), not significantly fewer (the share's one-sided 99.9 %
        upper bound reaches it), so that counting noise alone never fails it."""
        from scipy.stats import binomtest

        total, k = self.counts["inputs"], self.counts[key]
        print(f"{what} ({profile.name}): " + ", ".join(f"{name} {v}" for name, v in self.counts.items()))
        assert total, what
        reached = k / total if profile.seed is None else binomtest(k, total).proportion_ci(0.998).high
        assert reached >= MIN_ANALYSED, f"{what}: only {k} of {total} inputs reached the analysis ({dict(self.counts)})"


# --------------------------------------------------------------------------------- the base inputs
BASE = simulated(3).slice(0, 1500)
"""The paper's scenario with its impact (contact from sample 1144 to 1320), and 0.25 s of free motion first."""
assert np.any(BASE.contact_link > 0)


def _csv_text() -> str:
    return BASE.to_csv_bytes().decode()


CSV = _csv_text()
_META_LINE, _HEADER_LINE = CSV.split("\n", 2)[:2]
HEADER = _HEADER_LINE.split(",")
TABLE = np.array([[float(x) for x in line.split(",")] for line in CSV.split("\n")[2:] if line])


def _model_text() -> str:
    from impactid.model import Planar3Model
    from impactid.robots.planar_arm import RobotParams

    return json.dumps({"model": Planar3Model.from_params(RobotParams(), source="exact").to_dict()}, indent=1)


MODEL = _model_text()

CONFIG = '''
[[set]]
name = "tiny"
sensors = "ideal"
links = [3]
impact_runs = 2
free_runs = 1
calibration_runs = 2
quick_runs = [2, 1, 2]
estimators = ["direct", {id = "momentum", label = "momentum K=80", params = {gain = 80.0}}]
'''

# ---------------------------------------------------------------------------- byte-level mutations
TOKENS = ["nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "-0", "1_0", "١٢", "0x1f", "", ",", ",,", "\n",
          "\r\n", "\t", ";", '"', "'", "#", "é", "\x00", "\ufeff", "[", "]", "{", "}", "=", "true", "null", "-",
          "9" * 40, "t", "q1", "tau_m1", "contact_link", "../../x", "1e9", "-1"]


def mutations(tokens: list[str] | None = None) -> st.SearchStrategy:
    """Up to four edits of a text, each with a token from ``tokens`` (default :data:`TOKENS`) or any short text."""
    op = st.sampled_from(["replace", "insert", "delete", "duplicate_line", "drop_line", "swap_lines", "truncate"])
    token = st.one_of(st.sampled_from(TOKENS if tokens is None else tokens), st.text(max_size=6))
    return st.lists(st.tuples(op, st.floats(0, 1), st.floats(0, 1), token), min_size=1, max_size=4)


def mutate_text(text: str, edits: list) -> str:
    """Apply ``edits`` (op, where, where2, token) to ``text``."""
    for op, a, b, token in edits:
        n = len(text)
        i, j = sorted((int(a * n), int(b * n)))
        lines = text.split("\n")
        k, m = int(a * (len(lines) - 1)), int(b * (len(lines) - 1))
        if op == "replace":
            text = text[:i] + token + text[i + 1:]
        elif op == "insert":
            text = text[:i] + token + text[i:]
        elif op == "delete":
            text = text[:i] + text[i + min(j - i, 40) + 1:]
        elif op == "duplicate_line":
            text = "\n".join(lines[:k + 1] + [lines[k]] + lines[k + 1:])
        elif op == "drop_line":
            text = "\n".join(lines[:k] + lines[k + 1:])
        elif op == "swap_lines":
            lines[k], lines[m] = lines[m], lines[k]
            text = "\n".join(lines)
        else:
            text = text[:max(i, 1)]
    return text


# --------------------------------------------------------------------------- value-level mutations
COLUMN = st.integers(0, len(HEADER) - 1)
WHERE = st.floats(0, 1)
SEED = st.integers(0, 2**16)
MEASURED = st.sampled_from([h for h in HEADER if h.split("_")[0] in ("q", "qd", "qdd", "tau", "base") or h[:2] == "qd"
                            or (h[0] == "q" and h[1:].isdigit())])
"""The columns an estimator reads (positions, velocities, accelerations, torques, the base wrench)."""
SIGNAL_EDITS = st.lists(st.one_of(
    st.tuples(st.just("scale"), MEASURED, st.sampled_from([-1.0, 0.0, 0.5, 0.99, 1.01, 1.1, 2.0, 1e3])),
    st.tuples(st.just("offset"), MEASURED, st.sampled_from([-50.0, -1.0, 1e-3, 0.01, 1.0, 50.0])),
    st.tuples(st.just("noise"), MEASURED, st.sampled_from([1e-6, 1e-3, 0.1, 10.0]), SEED),
    st.tuples(st.just("bump"), WHERE, st.sampled_from(["tau_m1", "tau_m2", "tau_m3", "qd3", "q2"]),
              st.sampled_from([-200.0, -5.0, 0.5, 20.0, 300.0]), st.sampled_from([3, 30, 200])),
    st.tuples(st.just("jitter"), st.sampled_from([0.01, 0.05, 0.2]), SEED),
    st.tuples(st.just("cut"), st.floats(0, 0.6), st.sampled_from([400, 800, 1200, 1500])),
    st.tuples(st.just("freeze"), MEASURED, WHERE),
    st.tuples(st.just("quantize"), MEASURED, st.sampled_from([1e-6, 1e-3, 0.1])),
    st.tuples(st.just("decimate"), st.integers(2, 10)),
    st.tuples(st.just("meta"), st.sampled_from(["scenario", "extra", "drop"]), st.sampled_from([None, "x", 0.002])),
), min_size=1, max_size=2)
"""What a real log may do to its signals: a wrong sign, scale or unit, an offset, noise, a stuck sensor, an
encoder's quantization, an extra push or drift, a jittered clock, a cut, a lower rate, odd metadata."""
TABLE_EDITS = st.lists(st.one_of(
    st.tuples(st.just("scale"), COLUMN, st.sampled_from([-1.0, 0.0, 1e-3, 1e3, 1e9])),
    st.tuples(st.just("offset"), COLUMN, st.sampled_from([-1e3, 1e3, 1e9])),
    st.tuples(st.just("spike"), WHERE, COLUMN, st.sampled_from([0.0, 50.0, -1e3, 1e12, math.nan, math.inf])),
    st.tuples(st.just("gap"), WHERE, st.sampled_from([1, 2, 5, 40, 300])),
    st.tuples(st.just("repeat"), WHERE),
    st.tuples(st.just("reverse"), WHERE, st.integers(2, 50)),
    st.tuples(st.just("jitter"), st.sampled_from([0.6, 2.0]), SEED),
    st.tuples(st.just("cut"), st.floats(0, 1), st.sampled_from([1, 2, 100, 300])),
    st.tuples(st.just("freeze"), COLUMN, WHERE),
    st.tuples(st.just("swap"), COLUMN, COLUMN),
    st.tuples(st.just("meta"), st.sampled_from(["dt", "robot", "extra", "drop"]),
              st.sampled_from([0.002, -1.0, "ur5", "planar3", None, "x", 1e308])),
), min_size=1, max_size=3)
"""What breaks a log's table: any column (the clock, the truth) scaled or offset absurdly, a spike or a
non-finite cell, a gap, a repeated or reversed stretch of the clock, a cut too short, swapped columns."""


def mutate_table(edits: list) -> tuple[dict[str, Any], np.ndarray]:
    """The base log's metadata and rows (N, columns) after value-level ``edits``."""
    meta = json.loads(_META_LINE[len("# impactid "):])
    x = TABLE.copy()
    for edit in edits:
        op, args = edit[0], [HEADER.index(a) if isinstance(a, str) and a in HEADER else a for a in edit[1:]]
        n = x.shape[0]
        row = lambda f: min(int(f * n), max(n - 1, 0))  # noqa: E731
        if n == 0:
            break
        if op == "scale":
            x[:, args[0]] *= args[1]
        elif op == "offset":
            x[:, args[0]] += args[1]
        elif op == "noise":
            col, sigma, s = args
            x[:, col] += np.random.default_rng(s).normal(0.0, sigma, n)
        elif op == "spike":
            x[row(args[0]), args[1]] = args[2]
        elif op == "bump":  # a smooth extra push (or a sensor's drift) somewhere, a second event maybe
            where, name, amplitude, width = args
            k = np.arange(n) - row(where)
            x[:, name] += amplitude * np.exp(-0.5 * (k / width) ** 2)
        elif op == "gap":
            k = row(args[0])
            x = np.delete(x, slice(k, k + args[1]), axis=0)
        elif op == "repeat":
            k = row(args[0])
            x = np.insert(x, k, x[k], axis=0)
        elif op == "reverse":
            k = row(args[0])
            x[k:k + args[1], 0] = x[k:k + args[1], 0][::-1].copy()
        elif op == "jitter":
            amount, s = args
            x[:, 0] += np.random.default_rng(s).uniform(-0.5, 0.5, n) * amount * 1e-3
        elif op == "cut":
            a = row(args[0])
            x = x[a:a + args[1]]
        elif op == "freeze":
            k = row(args[1])
            x[k:, args[0]] = x[k, args[0]]
        elif op == "swap":
            x[:, [args[0], args[1]]] = x[:, [args[1], args[0]]]
        elif op == "quantize":
            x[:, args[0]] = np.round(x[:, args[0]] / args[1]) * args[1]
        elif op == "decimate":
            x = x[::args[0]]
        elif op == "meta":
            key, value = args
            if key == "drop":
                meta.pop("dt", None)
            elif key == "extra":
                meta["colour"] = value
            else:
                meta[key] = value
    return meta, x


def table_csv(meta: dict[str, Any], x: np.ndarray) -> str:
    """CSV text of a (possibly mutated) table in impactid's layout."""
    rows = [",".join(str(int(v)) if name == "contact_link" and math.isfinite(v) and v == int(v) else repr(float(v))
                     for name, v in zip(HEADER, r)) for r in x]
    return "# impactid " + json.dumps(meta, sort_keys=True) + "\n" + _HEADER_LINE + "\n" + "\n".join(rows) + "\n"


def table_arrays(meta: dict[str, Any], x: np.ndarray) -> dict[str, np.ndarray]:
    """The NPZ arrays of a (possibly mutated) table: columns grouped as :class:`Log` stores them."""
    groups = {"t": ["t"], "q": ["q1", "q2", "q3"], "qd": ["qd1", "qd2", "qd3"], "qdd": ["qdd1", "qdd2", "qdd3"],
              "tau_m": ["tau_m1", "tau_m2", "tau_m3"], "base_wrench": ["base_fx", "base_fz", "base_my"],
              "tau_ext": ["tau_ext1", "tau_ext2", "tau_ext3"], "force": ["fx", "fy", "fz"],
              "contact_link": ["contact_link"], "contact_d": ["contact_d"]}
    out = {}
    for key, names in groups.items():
        block = x[:, [HEADER.index(c) for c in names]]
        out[key] = block[:, 0] if key in ("t", "contact_link", "contact_d") else block
    link = out["contact_link"]
    if np.all(np.isfinite(link)) and np.all(link == np.round(link)):
        out["contact_link"] = link.astype(np.int64)
    out["meta"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8)
    return out


# --------------------------------------------------------------------------------------- the fuzzers
def test_the_base_log_is_analysed_and_its_impact_identified():
    """The fuzzers' starting point is not refused: its impact is found (so a mutation that keeps it, is fuzzed
    through the whole stage)."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "run.csv"
        path.write_text(table_csv(*mutate_table([("scale", 0, 1.0)])))
        code, out, err = run("identify", str(path), "--json")
    assert code == 0, err
    data = strict_json(out)
    assert data["status"] == "identified" and data["link"] == 3


def test_mutated_csv_logs(profile):
    mix = Mix()

    def one(kind, edits):
        mix.counts["inputs"] += 1
        text = mutate_text(CSV, edits) if kind == "text" else table_csv(*mutate_table(edits))
        with tempfile.TemporaryDirectory() as d:
            root = Path(d)
            path = root / "run.csv"
            path.write_text(text, encoding="utf-8", errors="surrogatepass")
            before = tree(root)
            code, out, err = run("identify", str(path), "--json")
            assert_contract(code, out, err, json_out=True, names=("run.csv",))
            assert tree(root) == before

    with mix.watching():
        profile.mix(220, {"signals": (5, SIGNAL_EDITS), "table": (1, TABLE_EDITS), "text": (1, mutations())}, one)
    mix.check("CSV logs", profile)
    assert mix.counts["analysed with an impact"] > 0 and mix.counts["identified"] > 0


NPZ_EDITS = st.lists(
    st.tuples(
        st.sampled_from(["nan", "inf", "huge", "float32", "int", "object", "structured", "reshape", "drop", "extra",
                         "meta", "transpose", "empty", "scalar", "bytes"]),
        st.sampled_from(["t", "q", "qd", "tau_m", "tau_ext", "meta", "contact_link"]),
        st.floats(0, 1),
    ),
    min_size=1, max_size=3,
)


def _structural_npz(arrays: dict[str, np.ndarray], path: Path, edits: list) -> None:
    """Write ``arrays`` to ``path`` after structural ``edits`` (dtypes, shapes, members, the zip's bytes)."""
    raw = None
    for op, key, where in edits:
        arr = None if arrays.get(key) is None else np.asarray(arrays[key])
        if op == "drop":
            arrays.pop(key, None)
        elif op == "extra":
            arrays[f"{key}_extra"] = np.zeros(3)
        elif op == "bytes":
            raw = where
        elif arr is None:
            continue
        elif op == "meta":
            arrays[key] = np.array(mutate_text(str(arr), [("insert", where, where, "{")]))
        elif op in ("nan", "inf", "huge") and arr.dtype.kind == "f" and arr.size:
            arr = arr.copy()
            arr.flat[int(where * (arr.size - 1))] = {"nan": np.nan, "inf": np.inf, "huge": 1e300}[op]
            arrays[key] = arr
        elif op == "float32":
            arrays[key] = arr.astype(np.float32) if arr.dtype.kind in "fi" else arr
        elif op == "int":
            arrays[key] = arr.astype(np.int64) if arr.dtype.kind in "fi" else arr
        elif op == "object":
            arrays[key] = np.array(["a"] * max(arr.size, 1), dtype=object).astype(str)
        elif op == "structured":
            arrays[key] = np.zeros(max(arr.shape[0] if arr.ndim else 1, 1), dtype=[("a", "f8"), ("b", "i4")])
        elif op == "reshape" and arr.size:
            arrays[key] = arr.reshape(-1)[: max(1, int(where * arr.size))]
        elif op == "transpose":
            arrays[key] = arr.T
        elif op == "empty":
            arrays[key] = arr.reshape(-1)[:0] if arr.ndim == 0 else arr[:0]
        elif op == "scalar":
            arrays[key] = np.float64(where)
    np.savez(path, **arrays)
    if raw is not None:  # flip bytes of the zip itself
        data = bytearray(path.read_bytes())
        i = int(raw * (len(data) - 8))
        data[i:i + 4] = b"\xff\x00\x7f\x13"
        path.write_bytes(bytes(data))


def test_mutated_npz_logs(profile):
    mix = Mix()

    def one(kind, edits):
        mix.counts["inputs"] += 1
        with tempfile.TemporaryDirectory() as d:
            root = Path(d)
            path = root / "run.npz"
            if kind != "structure":
                np.savez(path, **table_arrays(*mutate_table(edits)))
            else:
                _structural_npz(table_arrays(*mutate_table([])), path, edits)
            before = tree(root)
            code, out, err = run("identify", str(path), "--json")
            assert_contract(code, out, err, json_out=True, names=("run.npz",))
            assert tree(root) == before

    with mix.watching():
        profile.mix(128, {"signals": (6, SIGNAL_EDITS), "table": (1, TABLE_EDITS), "structure": (1, NPZ_EDITS)}, one)
    mix.check("NPZ logs", profile)
    assert mix.counts["analysed with an impact"] > 0


def _leaves(doc: Any, path: tuple = ()) -> list[tuple]:
    """Paths (keys and indices) of every scalar in a JSON document."""
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in _leaves(v, path + (k,))]
    if isinstance(doc, list):
        return [p for i, v in enumerate(doc) for p in _leaves(v, path + (i,))]
    return [path]


MODEL_LEAVES = _leaves(json.loads(MODEL))
LEAF = st.integers(0, len(MODEL_LEAVES) - 1)
SCALE = st.tuples(st.just("scale"), LEAF, st.sampled_from([1.0001, 1.01, 0.99, 1.05, 0.95]))
HOSTILE_MODEL_EDITS = st.lists(st.one_of(
    st.tuples(st.just("scale"), LEAF, st.sampled_from([-1.0, 0.0, 1e-9, 1e9, 0.8, 1.2, 2.0])),
    st.tuples(st.just("set"), LEAF, st.sampled_from([None, "x", [], {}, True, 1e308, -0.0, "NaN", [1, 2], "ur5"])),
    st.tuples(st.just("delete"), LEAF),
    st.tuples(st.just("add"), st.sampled_from(["colour", "theta2", "lengths ", ""]), st.sampled_from([1, "x", None])),
), min_size=1, max_size=2)
"""One or two hostile edits of a model file: a wrong type, a missing or unknown key, an absurd value or factor
(``SCALE``: a model off by up to a few percent, as a calibration's may be)."""


def mutate_model(edits: list) -> str:
    """The model file after value-level ``edits`` (still valid JSON, except for a deliberate ``NaN``)."""
    doc = json.loads(MODEL)
    for op, *args in edits:
        if op == "add":
            doc["model"][args[0]] = args[1]
            continue
        path = MODEL_LEAVES[args[0]]
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            value = parent[path[-1]]
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit removed or replaced its container
        if op == "scale":
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                parent[path[-1]] = value * args[1]
        elif op == "set":
            parent[path[-1]] = args[1]
        elif isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent.pop(path[-1])
    text = json.dumps(doc, indent=1)
    return text.replace('"NaN"', "NaN")


def test_mutated_model_files(profile):
    mix = Mix()

    def one(kind, edits):
        mix.counts["inputs"] += 1
        with tempfile.TemporaryDirectory() as d:
            root = Path(d)
            log = root / "run.csv"
            log.write_text(CSV)
            model = root / "model.json"
            model.write_text(mutate_text(MODEL, edits) if kind == "text" else mutate_model(edits),
                             encoding="utf-8", errors="surrogatepass")
            before = tree(root)
            code, out, err = run("identify", str(log), "--model", str(model), "--json")
            assert_contract(code, out, err, json_out=True, names=("model.json", "run.csv", "--model"))
            assert tree(root) == before

    with mix.watching():
        profile.mix(120, {"perturbed": (4, st.lists(SCALE, min_size=1, max_size=3)), "hostile": (1, HOSTILE_MODEL_EDITS),
                          "text": (1, mutations())}, one)
    mix.check("model files", profile)
    assert mix.counts["identified"] > 0


# benchmark files: the parsed document is edited and written back as TOML
def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_text(doc: dict[str, Any]) -> str:
    out = []
    for table in doc["set"]:
        out.append("[[set]]")
        out += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(out) + "\n"


VALID_VALUES = {
    "name": ["tiny2", "a-b_c", "x" * 40], "sensors": ["ideal", "realistic"], "links": [[1], [2], [3], [1, 2, 3]],
    "impact_runs": [0, 1, 5, 100], "free_runs": [0, 1, 3], "calibration_runs": [0, 1, 4],
    "quick_runs": [[1, 1, 1], [0, 0, 0], [5, 2, 3]], "force_range_n": [[20.0, 300.0], [1.0, 1.0], [50.0, 1e5]],
    "contact_time_s": [[0.01, 0.02], [0.1, 0.5]], "profiles": [["rectangular"], ["ramp", "half-sine"]],
    "length_error_m": [0.0, 0.002, 0.5], "mass_error_kg": [0.0, 0.01], "mass_error_rel": [0.0, 0.1],
    "com_error_m": [0.0, 0.01], "inertia_error_rel": [0.0, 0.2], "models": [["nominal"], ["calibrated", "nominal"]],
    "free_run_s": [0, 1.5, 3600], "description": ["", "a set", "é" * 600], "robot": ["planar3", "ur5", "panda"],
    "drive_torque_delay_s": [0.0, 0.01, 0.1], "drive_torque_bandwidth_hz": [0.0, 50.0, 1e6],
    "calibrate_load_friction": [True, False],
    "estimators": [["direct"], ["energy", "kalman"], [{"id": "direct", "params": {"cutoff_hz": 30.0}}],
                   [{"id": "kalman", "label": "k", "params": {"design": "kinematic"}}], ["base-wrench", "momentum-rts"]],
}
"""Values a benchmark file may hold, per key (edits with them reach the sets' checks and mostly pass)."""
HOSTILE_VALUES = st.sampled_from([
    0, -1, 10**9, 0.5, 1e308, math.inf, math.nan, True, "", "perfect", "../x", "ur99", [], [0], [300.0, 20.0], [9],
    ["nope"], ["nominal", "nominal"], ["no-such-estimator"], [{"id": "os:system"}], [{"label": "no id"}],
    [{"id": "momentum", "params": {"gian": 80.0}}], [{"id": "momentum", "label": "a·b"}], {"gain": 1.0},
])
CONFIG_EDIT_KINDS = {
    "valid": st.sampled_from([("set", key, v) for key, values in VALID_VALUES.items() for v in values]),
    "hostile": st.tuples(st.just("set"), st.sampled_from(sorted(VALID_VALUES) + ["colour"]), HOSTILE_VALUES),
    "delete": st.tuples(st.just("delete"), st.sampled_from(sorted(VALID_VALUES))),
    "second set": st.tuples(st.just("second set"), st.sampled_from(["tiny", "other"])),
}

def mutate_config(edits: list) -> str:
    doc = tomllib.loads(CONFIG)
    first = doc["set"][0]
    for op, *args in edits:
        if op == "set":
            first[args[0]] = args[1]
        elif op == "delete":
            first.pop(args[0], None)
        else:
            doc["set"].append({**first, "name": args[0]})
    return toml_text(doc)


def test_mutated_bench_configs(profile):
    """A mutated benchmark file either parses to valid sets whose estimators load (what a run needs), or is
    refused in one line that names the file, before any work and without writing anything."""
    from impactid.comparison.bench import prepare_bench

    mix = Mix()

    def one(kind, edits):
        mix.counts["inputs"] += 1
        text = mutate_text(CONFIG, edits) if kind == "text" else mutate_config(edits)
        try:
            sets = parse_config(text, "bench.toml")
            mix.counts["parsed"] += 1
            prepare_bench(sets)
        except (ConfigError, ValueError) as exc:
            assert "\n" not in str(exc)
            with tempfile.TemporaryDirectory() as d:
                root = Path(d)
                cfg = root / "bench.toml"
                cfg.write_text(text, encoding="utf-8", errors="surrogatepass")
                code, out, err = run("bench", "--config", str(cfg), "--out", str(root / "out"))
                assert_contract(code, out, err, json_out=False, names=("bench.toml",))
                assert code == 2 and tree(root) == {"bench.toml"}
            return
        mix.counts["analysed"] += 1  # accepted: the sets and their estimators are what a run would use
        for s in sets:  # what parsed is bounded and names only safe files
            assert 0 <= s.impact_runs <= 100_000 and "/" not in s.name and not s.name.startswith(".")

    valid = st.lists(CONFIG_EDIT_KINDS["valid"], min_size=1, max_size=3)
    hostile = st.lists(st.one_of(*(CONFIG_EDIT_KINDS[k] for k in ("hostile", "delete", "second set"))), min_size=1, max_size=2)
    profile.mix(120, {"valid": (4, valid), "hostile": (1, hostile), "text": (1, mutations())}, one)
    mix.check("benchmark files", profile)


def test_a_bench_on_hostile_names_writes_only_inside_out(tmp_path):
    cfg = tmp_path / "bench.toml"
    cfg.write_text(CONFIG.replace('label = "momentum K=80"', 'label = "../../../ESC/\\u0000x"'))
    code, out, err = run("bench", "--config", str(cfg), "--workers", "1", "--out", str(tmp_path / "out"))
    outside = tree(tmp_path) - {"bench.toml"} - {p for p in tree(tmp_path) if p.startswith("out")}
    assert code in (0, 2) and not outside, (err, outside)
    if code == 2:
        assert len(err.strip().splitlines()) == 1


def test_home_and_current_folder_are_refused_before_any_work(tmp_path, monkeypatch):
    home = tmp_path / "home"
    home.mkdir()
    (home / ".bashrc").write_text("mine")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(home)
    for target in ("~", ".", str(home)):
        code, out, err = run("bench", "--quick", "--out", target)
        assert code == 2 and len(err.strip().splitlines()) == 1, (target, err)
    assert sorted(p.name for p in home.iterdir()) == [".bashrc"]


def test_stale_staging_of_a_killed_run_is_cleaned_by_the_next(tmp_path):
    from impactid.io.outputs import OutputFolder

    with OutputFolder(tmp_path / "out", "bench") as first:
        first.write_text("a.txt", "1")
        first.commit()
    stale = tmp_path / "out" / ".impactid-staging-12345-dead"
    stale.mkdir()
    (stale / "half.json").write_text("{")
    with OutputFolder(tmp_path / "out", "bench") as second:
        second.write_text("a.txt", "2")
        second.commit()
    assert (tmp_path / "out" / "a.txt").read_text() == "2"
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".impactid-staging")]


def test_infinite_and_huge_numbers_on_the_command_line(tmp_path):
    log = tmp_path / "run.csv"
    log.write_text(CSV)
    for args, flag in ((["identify", str(log), "--threshold-window", "inf"], "--threshold-window"),
                       (["identify", str(log), "--threshold-window", "nan"], "--threshold-window"),
                       (["identify", str(log), "--threshold-window", "1e308"], "--threshold-window"),
                       (["identify", str(log), "--prior-d", "inf"], "--prior-d"),
                       (["calibrate", str(log), "--window", "inf", "--out", str(tmp_path / "m.json")], "--window"),
                       (["simulate", "--seed", str(2**80), "--out", str(tmp_path / "s.csv")], "--seed")):
        code, out, err = run(*args)
        assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (args, err)
        assert flag in err or "run.csv" in err, (args, err)
    assert tree(tmp_path) == {"run.csv"}
