"""Where estimators are found: the built-ins, entry points, and lazy ``"module:Class"`` strings.

Third-party packages register an estimator under the entry-point group ``impactid.estimators``::

    [project.entry-points."impactid.estimators"]
    my-observer = "my_package.observer:MyObserver"

Anywhere an id is accepted, ``"module:Class"`` works too.  Ids are unique: a plugin that reuses a
built-in's id, or two plugins with one id, is an error.  Nothing is imported until it is asked for.
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points
from typing import Any

from impactid.estimators.base import OUTPUTS, SIGNALS, Estimator

LOCALIZATIONS = ("auto", "cpf")

ENTRY_POINT_GROUP = "impactid.estimators"

BUILTINS: dict[str, str] = {
    "direct": "impactid.estimators.direct:DirectEstimator",
    "momentum": "impactid.estimators.momentum:MomentumObserver",
    "kalman": "impactid.estimators.kalman:KalmanEstimator",
    "energy": "impactid.estimators.energy:EnergyObserver",
    "base-wrench": "impactid.estimators.base_wrench:BaseWrenchObserver",
    "momentum-rts": "impactid.estimators.smoother:MomentumSmoother",
    "base-wrench-rts": "impactid.estimators.smoother:BaseWrenchSmoother",
    "iskandar": "impactid.estimators.iskandar:IskandarObserver",
    "zurlo": "impactid.estimators.zurlo:ZurloPipeline",
}
"""Built-in estimators: id -> ``"module:Class"``."""


class EstimatorLoadError(ValueError):
    """An estimator id or ``module:Class`` string that cannot be loaded (one-line message)."""


@functools.lru_cache(maxsize=1)
def _plugin_specs() -> dict[str, str]:
    """Entry points of the group, read once per process (scanning package metadata costs about 1 ms)."""
    specs: dict[str, str] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in BUILTINS:
            raise EstimatorLoadError(f"plugin estimator id {ep.name!r} ({ep.value}) duplicates a built-in")
        if ep.name in specs and specs[ep.name] != ep.value:
            raise EstimatorLoadError(f"duplicate estimator id {ep.name!r}: {specs[ep.name]} and {ep.value}")
        specs[ep.name] = ep.value
    return specs


def refresh() -> None:
    """Forget the cached entry points and loaded classes (after installing a plugin in a running process)."""
    _plugin_specs.cache_clear()
    _load.cache_clear()


def registered() -> dict[str, str]:
    """Every registered id (built-ins, then plugins) -> its ``"module:Class"`` string."""
    return {**BUILTINS, **_plugin_specs()}


def available() -> tuple[str, ...]:
    """Ids of every registered estimator, built-ins first."""
    return tuple(registered())


@functools.lru_cache(maxsize=64)
def _load(spec: str) -> type[Estimator]:
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise EstimatorLoadError(f"{spec!r} is not of the form 'module:Class'")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - any import failure is the plugin's, reported in one line
        raise EstimatorLoadError(f"cannot import {module_name!r} for estimator {spec!r}: {type(exc).__name__}: {exc}") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise EstimatorLoadError(f"module {module_name!r} has no {attr!r} (estimator {spec!r})")
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and issubclass(obj, Estimator)):
        raise EstimatorLoadError(f"{spec!r} is not a subclass of impactid.estimators.Estimator")
    return obj


def get_class(name: str) -> type[Estimator]:
    """The estimator class for a registered id or a ``"module:Class"`` string."""
    specs = registered()
    if name in specs:
        cls = _load(specs[name])
        if cls.id != name:
            raise EstimatorLoadError(f"estimator {specs[name]!r} is registered as {name!r} but declares id {cls.id!r}")
    elif ":" in name:
        cls = _load(name)
    else:
        raise EstimatorLoadError(f"unknown estimator {name!r}; available: {', '.join(specs)}")
    _check_declarations(cls)
    return cls


def make(name: str, **params: Any) -> Estimator:
    """A new estimator of id (or ``"module:Class"``) ``name`` with hyperparameters ``params``.

    An unknown hyperparameter is an error naming it.
    """
    cls = get_class(name)
    valid = cls._param_names()
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(f"{name}: unknown parameter {unknown[0]!r}; parameters: {', '.join(valid) or 'none'}")
    return cls(**params)


def _check_declarations(cls: type[Estimator]) -> None:
    if not cls.id or not isinstance(cls.id, str):
        raise EstimatorLoadError(f"{cls.__module__}.{cls.__name__} declares no id")
    bad = sorted(set(cls.needs | cls.uses) - set(SIGNALS))
    if bad:
        raise EstimatorLoadError(f"estimator {cls.id!r} declares unknown signal {bad[0]!r}; known: {', '.join(SIGNALS)}")
    if cls.output not in OUTPUTS:
        raise EstimatorLoadError(f"estimator {cls.id!r} declares output {cls.output!r}; known: {', '.join(OUTPUTS)}")
    if getattr(cls, "localization", "auto") not in LOCALIZATIONS:
        raise EstimatorLoadError(f"estimator {cls.id!r} declares localization {cls.localization!r}; known: "
                                 f"{', '.join(LOCALIZATIONS)}")
