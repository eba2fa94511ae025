"""Scenario sets: what the benchmark runs, loaded strictly from TOML into frozen dataclasses.

A benchmark file holds one or more ``[[set]]`` tables::

    [[set]]
    name = "ideal"                    # letters, digits, '.', '_', '-' (it names files)
    description = "The paper's set-up: ideal q, q_dot, q_ddot, tau_m; model errors of 2 mm and 10 g"
    robot = "planar3"                 # planar3 | panda | iiwa | ur5 | ur10 | path/to.urdf
    sensors = "ideal"                 # ideal | realistic
    links = [3]                       # links hit in the impact runs, drawn uniformly
    impact_runs = 60
    free_runs = 10                    # collision-free runs, for false alarms
    free_run_s = 20.0                 # length of each collision-free run (back-to-back moves)
    calibration_runs = 5              # collision-free runs that set the detection thresholds
    quick_runs = [8, 3, 2]            # impact, free, calibration runs with --quick
    force_range_n = [20.0, 300.0]
    contact_time_s = [0.1, 0.25]
    profiles = ["rectangular", "half-sine", "ramp"]
    length_error_m = 0.002            # planar3: model error of the estimators' model (0: exact)
    mass_error_kg = 0.01
    mass_error_rel = 0.05             # n-DoF: relative mass error per link
    com_error_m = 0.005               # n-DoF: centre-of-mass displacement per link
    inertia_error_rel = 0.1           # n-DoF: relative error of each link's central inertia
    models = ["nominal", "calibrated"]   # calibrated: identified from a 10 s excitation run of this set's plant;
                                      # friction: the nominal rigid body with friction identified from it
    estimators = ["direct", "momentum", { id = "direct", label = "direct 30 Hz", params = { cutoff_hz = 30.0 } },
                  { id = "zurlo", models = ["friction"] }]   # an estimator's own variants instead of the set's
    contacts = 1                      # 2: two contacts on different links, overlapping in time, in each impact run
    second_links = [4, 5, 6]          # contacts = 2: the second contact's links (the first's are 'links')
    calibrate_load_friction = false   # calibration fits load-dependent friction too (a fraction of |tau_m|)
    drive_torque_delay_s = 0.0        # the drive's data sheet: how late tau_m is logged (calibration undoes it)
    drive_torque_bandwidth_hz = 0.0   # ... and the bandwidth of its current filter (0: none)
    contact = "profile"               # profile: forces of the drawn profiles; body: a person's body region met at
                                      # the arm's own speed (ISO/TS 15066 Annex A; the force emerges)
    contact_kinds = ["transient", "clamping"]   # body contacts: free body region, or held against a surface
    body_regions = ["hands and fingers", "chest"]  # body contacts: regions drawn (default: all a link can meet)
    surface_tolerance_m = 0.005       # n-DoF: how far the real surface may lie from the meshes (default: the robot's)

Unknown keys are errors that name the key; so are unknown robots, sensors, profiles and links, values
of the wrong type, non-finite numbers and run counts beyond :data:`MAX_RUNS`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from impactid.util.names import PRESET_NAMES, ROBOT_PRESETS, SENSOR_NAMES
from impactid.io.outputs import OutputError, check_name

PROFILES = ("rectangular", "half-sine", "ramp")
CONTACTS = ("profile", "body")
"""How impacts are made: force profiles applied to a point, or a body region's spring met by the link."""
MODEL_VARIANTS = ("nominal", "calibrated", "friction")
"""What model the estimators get: the nominal one (off by the set's model errors), the one calibrated from
a collision-free excitation run of the set's plant and sensors, and/or the nominal rigid body with only
the friction identified from that run (``impactid calibrate --fit friction``: Zurlo 2023's virtual joint
torque)."""
CALIBRATED_SUFFIX = " · calibrated"
"""Appended to an estimator's label for its calibrated-model variant."""
VARIANT_SUFFIX = {"nominal": "", "calibrated": CALIBRATED_SUFFIX, "friction": " · friction identified"}
"""Appended to an estimator's label for each model variant."""
MAX_RUNS = 100_000
"""Most runs of one kind in a set."""
MAX_CONFIG_BYTES = 1_000_000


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
    models : tuple of str or None
        The model variants this estimator runs with (None: the set's).
    """

    id: str
    label: str
    params: tuple[tuple[str, Any], ...] = ()
    models: tuple[str, ...] | None = None

    @property
    def kwargs(self) -> dict[str, Any]:
        """Hyperparameters as keyword arguments."""
        return dict(self.params)


@dataclass(frozen=True)
class ScenarioSet:
    """A family of runs that every estimator sees identically (see the module docstring for the keys)."""

    name: str
    description: str = ""
    robot: str = "planar3"
    sensors: str = "ideal"
    links: tuple[int, ...] = (3,)
    impact_runs: int = 60
    free_runs: int = 10
    free_run_s: float = 0.0
    calibration_runs: int = 5
    quick_runs: tuple[int, int, int] = (8, 3, 2)
    force_range_n: tuple[float, float] = (20.0, 300.0)
    contact_time_s: tuple[float, float] = (0.1, 0.25)
    profiles: tuple[str, ...] = PROFILES
    length_error_m: float = 0.002
    mass_error_kg: float = 0.01
    mass_error_rel: float = 0.05
    com_error_m: float = 0.005
    inertia_error_rel: float = 0.1
    models: tuple[str, ...] = ("nominal",)
    estimators: tuple[EstimatorSpec, ...] = field(default_factory=tuple)
    calibrate_load_friction: bool = False
    drive_torque_delay_s: float = 0.0
    drive_torque_bandwidth_hz: float = 0.0
    contact: str = "profile"
    contact_kinds: tuple[str, ...] = ("transient", "clamping")
    body_regions: tuple[str, ...] = ()
    contacts: int = 1
    second_links: tuple[int, ...] = ()
    surface_tolerance_m: float | None = None

    def labels(self) -> list[tuple[EstimatorSpec, str, str]]:
        """(spec, model variant, label) of every column this set produces."""
        out = []
        for spec in self.estimators:
            for variant in spec.models or self.models:
                out.append((spec, variant, spec.label + VARIANT_SUFFIX[variant]))
        return out

    @property
    def variants(self) -> tuple[str, ...]:
        """Every model variant some estimator of the set runs with."""
        return tuple(v for v in MODEL_VARIANTS if any(variant == v for _, variant, _ in self.labels()))

    def counts(self, quick: bool) -> tuple[int, int, int]:
        """(impact, free, calibration) run counts."""
        return self.quick_runs if quick else (self.impact_runs, self.free_runs, self.calibration_runs)

    @property
    def planar(self) -> bool:
        """Whether the set runs the paper's planar arm."""
        return self.robot == "planar3"

    @property
    def exact_model(self) -> bool:
        """Whether the estimators get the plant's exact model (no model error)."""
        if self.planar:
            return self.length_error_m == 0 and self.mass_error_kg == 0
        return self.mass_error_rel == 0 and self.com_error_m == 0 and self.inertia_error_rel == 0


_KEYS = {f.name for f in fields(ScenarioSet)}


def _fail(where: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {message}")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _pair(value: Any, key: str, where: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2 and all(_number(v) for v in value)):
        raise _fail(where, f"{key!r} must be a list of two finite numbers")
    low, high = float(value[0]), float(value[1])
    if not 0 < low <= high:
        raise _fail(where, f"{key!r} must be [low, high] with 0 < low <= high")
    return low, high


def _param_value(value: Any, where: str, key: str) -> Any:
    if isinstance(value, bool) or _number(value) or isinstance(value, str) or value is None:
        return value
    if isinstance(value, list) and value and all(_number(v) for v in value):
        return tuple(float(v) for v in value)
    raise _fail(where, f"estimator parameter {key!r} must be a number, a string, a boolean or a list of numbers")


def _estimators(value: Any, where: str) -> tuple[EstimatorSpec, ...]:
    if not isinstance(value, list) or not value:
        raise _fail(where, "'estimators' must be a non-empty list")
    specs = []
    for entry in value:
        if isinstance(entry, str):
            specs.append(EstimatorSpec(id=entry, label=entry))
            continue
        if not isinstance(entry, dict):
            raise _fail(where, f"an estimator entry must be an id or a table, got {str(entry)[:40]!r}")
        unknown = sorted(set(entry) - {"id", "label", "params", "models"})
        if unknown:
            raise _fail(where, f"unknown estimator key {unknown[0]!r}")
        if not isinstance(entry.get("id"), str) or not entry["id"]:
            raise _fail(where, "an estimator table needs an 'id'")
        label = entry.get("label", entry["id"])
        if not isinstance(label, str) or not label.strip() or len(label) > 60 or "·" in label:
            raise _fail(where, f"estimator label {str(label)[:40]!r} must be a short text without '·'")
        params = entry.get("params", {})
        if not isinstance(params, dict):
            raise _fail(where, f"'params' of estimator {entry['id']!r} must be a table")
        frozen = tuple(sorted((k, _param_value(v, where, k)) for k, v in params.items()))
        models = entry.get("models")
        if models is not None and (not (isinstance(models, list) and models and all(
                isinstance(m, str) and m in MODEL_VARIANTS for m in models)) or len(set(models)) != len(models)):
            raise _fail(where, f"'models' of estimator {entry['id']!r} must be a list of distinct variants from "
                               f"{', '.join(MODEL_VARIANTS)}")
        specs.append(EstimatorSpec(id=entry["id"], label=label, params=frozen,
                                   models=None if models is None else tuple(models)))
    labels = [s.label for s in specs]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise _fail(where, f"duplicate estimator label {dup[0]!r}")
    return tuple(specs)


def _count(data: dict[str, Any], key: str, where: str) -> int:
    value = data[key]
    if not (isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_RUNS):
        raise _fail(where, f"{key!r} must be an integer in 0..{MAX_RUNS}")
    return value


def parse_set(data: dict[str, Any], where: str) -> ScenarioSet:
    """One ``[[set]]`` table -> ScenarioSet, strictly."""
    if not isinstance(data, dict):
        raise _fail(where, "a set must be a table")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _fail(where, f"unknown key {unknown[0]!r}")
    if not isinstance(data.get("name"), str) or not data["name"]:
        raise _fail(where, "a set needs a 'name'")
    try:
        check_name(data["name"], "set name")
    except OutputError as exc:
        raise _fail(where, str(exc)) from None
    where = f"{where} (set {data['name']!r})"
    kw: dict[str, Any] = {"name": data["name"]}
    if "description" in data:
        if not isinstance(data["description"], str):
            raise _fail(where, "'description' must be text")
        kw["description"] = data["description"][:500]
    robot = data.get("robot", "planar3")
    if not isinstance(robot, str):
        raise _fail(where, "'robot' must be a robot name or a URDF path")
    from impactid.robots import RobotError, get_robot

    try:
        spec = get_robot(robot)
    except RobotError as exc:
        raise _fail(where, str(exc)) from None
    kw["robot"] = robot
    if "sensors" in data:
        if not isinstance(data["sensors"], str) or data["sensors"] not in SENSOR_NAMES:
            raise _fail(where, f"unknown sensors {str(data['sensors'])[:40]!r}; known: {', '.join(SENSOR_NAMES)}")
        kw["sensors"] = data["sensors"]
    n = spec.n_joints
    if "links" in data:
        links = data["links"]
        if not (isinstance(links, list) and links and all(isinstance(x, int) and not isinstance(x, bool)
                                                          and 1 <= x <= n for x in links)):
            raise _fail(where, f"'links' must be a non-empty list of links 1..{n}")
        kw["links"] = tuple(int(x) for x in links)
    elif not spec.planar:
        kw["links"] = tuple(range(1, n + 1))
    for key in ("impact_runs", "free_runs", "calibration_runs"):
        if key in data:
            kw[key] = _count(data, key, where)
    if "free_run_s" in data:
        if not (_number(data["free_run_s"]) and 0 <= data["free_run_s"] <= 3600):
            raise _fail(where, "'free_run_s' must be a number of seconds in 0..3600 (0: one move)")
        kw["free_run_s"] = float(data["free_run_s"])
    if "quick_runs" in data:
        q = data["quick_runs"]
        if not (isinstance(q, list) and len(q) == 3 and all(isinstance(x, int) and not isinstance(x, bool)
                                                            and 0 <= x <= MAX_RUNS for x in q)):
            raise _fail(where, "'quick_runs' must be three integers [impact, free, calibration]")
        kw["quick_runs"] = tuple(q)
    if "force_range_n" in data:
        kw["force_range_n"] = _pair(data["force_range_n"], "force_range_n", where)
        if kw["force_range_n"][1] > 1e5:
            raise _fail(where, "'force_range_n' above 100 kN is not a collision")
    if "contact_time_s" in data:
        kw["contact_time_s"] = _pair(data["contact_time_s"], "contact_time_s", where)
        if kw["contact_time_s"][1] > 0.5:
            raise _fail(where, "'contact_time_s' must stay within 0.5 s (the contact happens during one move)")
    if "profiles" in data:
        profiles = data["profiles"]
        if not (isinstance(profiles, list) and profiles and all(isinstance(p, str) for p in profiles)):
            raise _fail(where, "'profiles' must be a non-empty list of names")
        bad = [p for p in profiles if p not in PROFILES]
        if bad:
            raise _fail(where, f"unknown profile {bad[0][:40]!r}; known: {', '.join(PROFILES)}")
        kw["profiles"] = tuple(profiles)
    for key in ("length_error_m", "mass_error_kg", "mass_error_rel", "com_error_m", "inertia_error_rel"):
        if key in data:
            if not (_number(data[key]) and 0 <= data[key] <= 0.5):
                raise _fail(where, f"{key!r} must be a number in 0..0.5")
            kw[key] = float(data[key])
    if "models" in data:
        models = data["models"]
        if not (isinstance(models, list) and models and all(isinstance(m, str) and m in MODEL_VARIANTS for m in models)) \
                or len(set(models)) != len(models):
            raise _fail(where, f"'models' must be a list of distinct variants from {', '.join(MODEL_VARIANTS)}")
        kw["models"] = tuple(models)
    kw["estimators"] = _estimators(data.get("estimators"), where)
    if "calibrate_load_friction" in data:
        if not isinstance(data["calibrate_load_friction"], bool):
            raise _fail(where, "'calibrate_load_friction' must be true or false")
        kw["calibrate_load_friction"] = data["calibrate_load_friction"]
    for key, top in (("drive_torque_delay_s", 0.1), ("drive_torque_bandwidth_hz", 1e6)):
        if key in data:
            if not (_number(data[key]) and 0 <= data[key] <= top):
                raise _fail(where, f"{key!r} must be a number in 0..{top:g}")
            kw[key] = float(data[key])
    if "contact" in data:
        if not isinstance(data["contact"], str) or data["contact"] not in CONTACTS:
            raise _fail(where, f"'contact' must be one of {', '.join(CONTACTS)}")
        kw["contact"] = data["contact"]
    if "contacts" in data:
        if data["contacts"] not in (1, 2) or isinstance(data["contacts"], bool):
            raise _fail(where, "'contacts' must be 1 or 2")
        kw["contacts"] = int(data["contacts"])
    if "second_links" in data:
        second = data["second_links"]
        if not (isinstance(second, list) and second and all(isinstance(x, int) and not isinstance(x, bool)
                                                            and 1 <= x <= n for x in second)):
            raise _fail(where, f"'second_links' must be a non-empty list of links 1..{n}")
        if kw.get("contacts", 1) != 2:
            raise _fail(where, "'second_links' goes with contacts = 2")
        kw["second_links"] = tuple(int(x) for x in second)
    if kw.get("contacts", 1) == 2:
        if data.get("contact", "profile") != "profile":
            raise _fail(where, "two contacts are drawn as force profiles ('contact' = \"profile\")")
        first = kw.get("links", (3,) if spec.planar else tuple(range(3, n + 1)))
        if "links" not in data and not spec.planar:
            kw["links"] = first
        second = kw.get("second_links") or tuple(k for k in range(1 if spec.planar else 2, n + 1))
        if all(s2 == f for f in first for s2 in second):
            raise _fail(where, "two contacts need two different links: 'second_links' holds only the first's")
        kw["second_links"] = second
    from impactid.plant.human import BODY_REGIONS, CONTACT_KINDS

    for key, known in (("contact_kinds", CONTACT_KINDS), ("body_regions", tuple(BODY_REGIONS))):
        if key in data:
            value = data[key]
            if not (isinstance(value, list) and value and all(isinstance(v, str) and v in known for v in value)) \
                    or len(set(value)) != len(value):
                raise _fail(where, f"{key!r} must be a list of distinct names from: {', '.join(known)}")
            kw[key] = tuple(value)
    if "surface_tolerance_m" in data:
        if spec.planar:
            raise _fail(where, "'surface_tolerance_m' applies to n-DoF robots (3-D localization)")
        if not (_number(data["surface_tolerance_m"]) and 0 <= data["surface_tolerance_m"] <= 0.1):
            raise _fail(where, "'surface_tolerance_m' must be a number of metres in 0..0.1")
        kw["surface_tolerance_m"] = float(data["surface_tolerance_m"])
    return ScenarioSet(**kw)


def parse_config(text: str, source: str) -> tuple[ScenarioSet, ...]:
    """A benchmark TOML document -> its scenario sets."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply to be a benchmark file") from None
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
    from impactid.io.inputfiles import read_text

    return parse_config(read_text(path, "benchmark file", MAX_CONFIG_BYTES, ConfigError), str(path))


def preset_sets(name: str) -> tuple[ScenarioSet, ...]:
    """Every scenario set of a built-in preset (a robot's preset holds its realistic, ideal and exact sets)."""
    if name not in PRESET_NAMES + ROBOT_PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESET_NAMES + ROBOT_PRESETS)}")
    text = resources.files("impactid.comparison").joinpath("presets", f"{name}.toml").read_text()
    return parse_config(text, f"preset {name}")


def preset(name: str) -> ScenarioSet:
    """The main scenario set of a built-in preset (see :data:`impactid.util.names.PRESET_NAMES` and
    ``ROBOT_PRESETS``; for a robot, its realistic set)."""
    return preset_sets(name)[0]
