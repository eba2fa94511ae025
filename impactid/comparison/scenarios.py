"""Scenario sets: what the benchmark runs, loaded strictly from TOML into frozen dataclasses.

A benchmark file holds one or more ``[[set]]`` tables::

    [[set]]
    name = "paper"
    description = "The paper's set-up: ideal q, q_dot, q_ddot, tau_m; model errors of 2 mm and 10 g"
    sensors = "ideal"                 # ideal | realistic
    links = [3]                       # links hit in the impact runs, drawn uniformly
    impact_runs = 60
    free_runs = 10                    # collision-free runs, for false alarms
    calibration_runs = 5              # collision-free runs that set the detection thresholds
    quick_runs = [8, 3, 2]            # impact, free, calibration runs with --quick
    force_range_n = [20.0, 300.0]
    contact_time_s = [0.1, 0.25]
    profiles = ["rectangular", "half-sine", "ramp"]
    length_error_m = 0.002            # model error of the estimators' model (0 for the exact model)
    mass_error_kg = 0.01
    models = ["nominal", "calibrated"]   # calibrated: identified from a 10 s excitation run of this set's plant
    estimators = ["direct", "momentum", { id = "direct", label = "direct 30 Hz", params = { cutoff_hz = 30.0 } }]

Unknown keys are errors that name the key; so are unknown sensors, profiles and links.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from impactid.plant.impacts import PROFILES
from impactid.plant.sensors import SENSOR_PRESETS

PRESET_NAMES = ("paper", "realistic", "links12")
MODEL_VARIANTS = ("nominal", "calibrated")
"""What model the estimators get: the nominal one (Table 2 off by the set's model errors) and/or the one
calibrated from a collision-free excitation run of the set's plant and sensors."""
CALIBRATED_SUFFIX = " · calibrated"
"""Appended to an estimator's label for its calibrated-model variant."""
"""Built-in scenario sets, in the order the default benchmark runs them."""


class ConfigError(ValueError):
    """A benchmark configuration that cannot be used (one-line message naming the problem)."""


@dataclass(frozen=True)
class EstimatorSpec:
    """One estimator column of the comparison.

    Parameters
    ----------
    id : str
        Registry id or ``module:Class``.
    label : str
        Column name in tables and figures (unique within a set).
    params : tuple of (str, value)
        Hyperparameters, as sorted pairs (hashable, order-independent).
    """

    id: str
    label: str
    params: tuple[tuple[str, Any], ...] = ()

    @property
    def kwargs(self) -> dict[str, Any]:
        """Hyperparameters as keyword arguments."""
        return dict(self.params)


@dataclass(frozen=True)
class ScenarioSet:
    """A family of runs that every estimator sees identically (see the module docstring for the keys)."""

    name: str
    description: str = ""
    sensors: str = "ideal"
    links: tuple[int, ...] = (3,)
    impact_runs: int = 60
    free_runs: int = 10
    calibration_runs: int = 5
    quick_runs: tuple[int, int, int] = (8, 3, 2)
    force_range_n: tuple[float, float] = (20.0, 300.0)
    contact_time_s: tuple[float, float] = (0.1, 0.25)
    profiles: tuple[str, ...] = PROFILES
    length_error_m: float = 0.002
    mass_error_kg: float = 0.01
    models: tuple[str, ...] = ("nominal",)
    estimators: tuple[EstimatorSpec, ...] = field(default_factory=tuple)

    def labels(self) -> list[tuple[EstimatorSpec, str, str]]:
        """(spec, model variant, label) of every column this set produces."""
        out = []
        for spec in self.estimators:
            for variant in self.models:
                out.append((spec, variant, spec.label if variant == "nominal" else spec.label + CALIBRATED_SUFFIX))
        return out

    def counts(self, quick: bool) -> tuple[int, int, int]:
        """(impact, free, calibration) run counts."""
        return self.quick_runs if quick else (self.impact_runs, self.free_runs, self.calibration_runs)


_KEYS = {f.name for f in fields(ScenarioSet)}


def _fail(where: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {message}")


def _pair(value: Any, key: str, where: str, kind: type = float) -> tuple[Any, Any]:
    if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
        raise _fail(where, f"{key!r} must be a list of two numbers")
    low, high = kind(value[0]), kind(value[1])
    if not low <= high:
        raise _fail(where, f"{key!r} must be [low, high] with low <= high")
    return low, high


def _estimators(value: Any, where: str) -> tuple[EstimatorSpec, ...]:
    if not isinstance(value, list) or not value:
        raise _fail(where, "'estimators' must be a non-empty list")
    specs = []
    for entry in value:
        if isinstance(entry, str):
            specs.append(EstimatorSpec(id=entry, label=entry))
            continue
        if not isinstance(entry, dict):
            raise _fail(where, f"an estimator entry must be an id or a table, got {entry!r}")
        unknown = sorted(set(entry) - {"id", "label", "params"})
        if unknown:
            raise _fail(where, f"unknown estimator key {unknown[0]!r}")
        if not isinstance(entry.get("id"), str):
            raise _fail(where, "an estimator table needs an 'id'")
        params = entry.get("params", {})
        if not isinstance(params, dict):
            raise _fail(where, f"'params' of estimator {entry['id']!r} must be a table")
        frozen = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in params.items()))
        specs.append(EstimatorSpec(id=entry["id"], label=str(entry.get("label", entry["id"])), params=frozen))
    labels = [s.label for s in specs]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise _fail(where, f"duplicate estimator label {dup[0]!r}")
    return tuple(specs)


def parse_set(data: dict[str, Any], where: str) -> ScenarioSet:
    """One ``[[set]]`` table -> ScenarioSet, strictly."""
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _fail(where, f"unknown key {unknown[0]!r}")
    if not isinstance(data.get("name"), str) or not data["name"]:
        raise _fail(where, "a set needs a 'name'")
    where = f"{where} (set {data['name']!r})"
    kw: dict[str, Any] = {"name": data["name"]}
    if "description" in data:
        kw["description"] = str(data["description"])
    if "sensors" in data:
        if data["sensors"] not in SENSOR_PRESETS:
            raise _fail(where, f"unknown sensors {data['sensors']!r}; known: {', '.join(SENSOR_PRESETS)}")
        kw["sensors"] = data["sensors"]
    if "links" in data:
        links = data["links"]
        if not (isinstance(links, list) and links and all(x in (1, 2, 3) for x in links)):
            raise _fail(where, "'links' must be a non-empty list of 1, 2 and 3")
        kw["links"] = tuple(int(x) for x in links)
    for key in ("impact_runs", "free_runs", "calibration_runs"):
        if key in data:
            if not (isinstance(data[key], int) and not isinstance(data[key], bool) and data[key] >= 0):
                raise _fail(where, f"{key!r} must be a non-negative integer")
            kw[key] = data[key]
    if "quick_runs" in data:
        q = data["quick_runs"]
        if not (isinstance(q, list) and len(q) == 3 and all(isinstance(x, int) and x >= 0 for x in q)):
            raise _fail(where, "'quick_runs' must be three non-negative integers [impact, free, calibration]")
        kw["quick_runs"] = tuple(q)
    if "force_range_n" in data:
        kw["force_range_n"] = _pair(data["force_range_n"], "force_range_n", where)
        if kw["force_range_n"][0] <= 0:
            raise _fail(where, "'force_range_n' must be positive")
    if "contact_time_s" in data:
        kw["contact_time_s"] = _pair(data["contact_time_s"], "contact_time_s", where)
        if kw["contact_time_s"][0] <= 0:
            raise _fail(where, "'contact_time_s' must be positive")
    if "profiles" in data:
        profiles = data["profiles"]
        if not (isinstance(profiles, list) and profiles):
            raise _fail(where, "'profiles' must be a non-empty list")
        bad = [p for p in profiles if p not in PROFILES]
        if bad:
            raise _fail(where, f"unknown profile {bad[0]!r}; known: {', '.join(PROFILES)}")
        kw["profiles"] = tuple(profiles)
    for key in ("length_error_m", "mass_error_kg"):
        if key in data:
            if not (isinstance(data[key], (int, float)) and data[key] >= 0):
                raise _fail(where, f"{key!r} must be a non-negative number")
            kw[key] = float(data[key])
    if "models" in data:
        models = data["models"]
        if not (isinstance(models, list) and models and all(m in MODEL_VARIANTS for m in models)) or len(set(models)) != len(models):
            raise _fail(where, f"'models' must be a list of distinct variants from {', '.join(MODEL_VARIANTS)}")
        kw["models"] = tuple(models)
    kw["estimators"] = _estimators(data.get("estimators"), where)
    return ScenarioSet(**kw)


def parse_config(text: str, source: str) -> tuple[ScenarioSet, ...]:
    """A benchmark TOML document -> its scenario sets."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - {"set"})
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r} (a benchmark file holds [[set]] tables)")
    tables = data.get("set")
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{source}: no [[set]] table")
    sets = tuple(parse_set(t, f"{source}, set {i + 1}") for i, t in enumerate(tables))
    names = [s.name for s in sets]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{source}: duplicate set name {dup[0]!r}")
    return sets


def load_config(path: str | Path) -> tuple[ScenarioSet, ...]:
    """Scenario sets of a benchmark file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    return parse_config(path.read_text(), str(path))


def preset(name: str) -> ScenarioSet:
    """A built-in scenario set by name (see :data:`PRESET_NAMES`)."""
    if name not in PRESET_NAMES:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESET_NAMES)}")
    text = resources.files("impactid.comparison").joinpath("presets", f"{name}.toml").read_text()
    (scenario_set,) = parse_config(text, f"preset {name}")
    return scenario_set
