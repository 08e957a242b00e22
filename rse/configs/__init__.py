"""One frozen config per experiment, a field per hyperparameter with the paper section it
comes from, and its profiles (``smoke``, ``default``, ``paper``) as named presets.

Each experiment's module (``reacher_fixed``, ``reacher_random``, ``mover``, ``flappy``,
``mario``) holds its config class and its profiles and lists them in its ``CONFIGS`` and
``PROFILES``; the modules of :data:`SHARED_MODULES` hold what several share (``base``:
every experiment's; ``reacher``: the two reacher experiments' task). This package
collects every experiment module (:data:`CONFIGS`, :data:`PROFILES`: a new experiment's
module is found without an edit here) and builds configs (:func:`make_config`).
"""

from __future__ import annotations

import dataclasses
import pkgutil
from collections.abc import Sequence
from importlib import import_module
from typing import Any

from rse.configs.base import (
    RECORDER_VERSION,
    Claim,
    DDPGExperimentConfig,
    ExperimentConfig,
    RewardVariant,
    StateModelSpec,
    param,
)
from rse.errors import RseInputError

#: the modules of this package that define no experiment: bases that experiments share
SHARED_MODULES = ("base", "reacher")


def _collect() -> tuple[dict[str, type[ExperimentConfig]], dict[str, dict[str, dict[str, Any]]]]:
    """Every experiment module of this package (all but :data:`SHARED_MODULES`) and what
    it defines: its ``CONFIGS`` (experiment → config class) and ``PROFILES`` (experiment
    → profile → field values), ordered by the paper's section."""
    configs: dict[str, type[ExperimentConfig]] = {}
    profiles: dict[str, dict[str, dict[str, Any]]] = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name in SHARED_MODULES:
            continue
        module = import_module(f"{__name__}.{info.name}")
        for name, cls in module.CONFIGS.items():
            if cls.experiment != name or name in configs:
                raise RuntimeError(f"rse.configs.{info.name}: experiment {name!r} clashes")
            configs[name], profiles[name] = cls, module.PROFILES[name]
    order = sorted(configs, key=lambda n: configs[n].section)
    return {n: configs[n] for n in order}, {n: profiles[n] for n in order}


#: experiment name → its config class, and → its profiles (``smoke``, ``default``,
#: ``paper``, …: field values over the class's defaults)
CONFIGS, PROFILES = _collect()

#: config fields holding agent settings, overridable with a dict of their fields
SETTINGS_FIELDS = ("ddpg", "dqn", "a2c")


def make_config(experiment: str, profile: str, **overrides: Any) -> ExperimentConfig:
    """The frozen config of ``experiment`` at ``profile``, with single fields overridden
    (``ddpg``, ``dqn`` and ``a2c`` accept a dict of their settings' fields, applied over
    the experiment's own settings)."""
    if experiment not in CONFIGS:
        raise RseInputError(f"unknown experiment {experiment!r}; known: {', '.join(CONFIGS)}")
    if profile not in PROFILES[experiment]:
        raise RseInputError(
            f"unknown profile {profile!r}; known: {', '.join(PROFILES[experiment])}"
        )
    cls = CONFIGS[experiment]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {**PROFILES[experiment][profile]}
    for k, v in overrides.items():
        if k not in fields:
            raise RseInputError(f"unknown config field {k!r} for {experiment}")
        if k in SETTINGS_FIELDS and isinstance(v, dict):
            v = {**values.get(k, {}), **v}
        values[k] = v
    for k in SETTINGS_FIELDS:
        if isinstance(values.get(k), dict):
            try:
                values[k] = dataclasses.replace(fields[k].default_factory(), **values[k])
            except TypeError as e:
                raise RseInputError(f"bad {k} settings: {e}") from e
    for k, v in values.items():
        if isinstance(v, list):  # from JSON or papermill
            values[k] = tuple(v)
    return cls(**values)


def parse_overrides(experiment: str, profile: str, items: Sequence[str]) -> dict[str, Any]:
    """``--set FIELD=VALUE`` items as :func:`make_config`'s overrides, each checked against
    the field's value at ``profile``: ``VALUE`` is read as JSON (``1e-4``, ``true``,
    ``[400, 300]``, ``null``), else as a string; ``SETTINGS.FIELD`` (e.g.
    ``ddpg.learning_rate=1e-4``) sets one field of an agent's settings. An integer is
    taken for a float field; any other change of type is an error, as is an unknown
    field. The store's hash is the config's, as for any override.

    :param experiment: the experiment's name.
    :param profile: the profile whose values the overrides replace.
    :param items: the ``FIELD=VALUE`` strings, in order (a later one wins).
    :raises RseInputError: one line naming the bad item.
    """
    import json

    base = make_config(experiment, profile)
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise RseInputError(f"--set {item!r}: expected FIELD=VALUE (e.g. agent_episodes=100)")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        top, _, sub = key.partition(".")
        if not hasattr(base, top) or top not in {f.name for f in dataclasses.fields(base)}:
            raise RseInputError(f"--set {item!r}: {experiment} has no config field {top!r}")
        holder = getattr(base, top)
        if sub:
            if top not in SETTINGS_FIELDS or not dataclasses.is_dataclass(holder):
                raise RseInputError(f"--set {item!r}: {top!r} has no fields to set")
            if sub not in {f.name for f in dataclasses.fields(holder)}:
                raise RseInputError(f"--set {item!r}: {top} has no field {sub!r}")
            current = getattr(holder, sub)
        else:
            current = holder
        value = _same_type(item, current, value)
        if sub:
            out.setdefault(top, {})[sub] = value
        else:
            out[key] = value
    return out


def _same_type(item: str, current: Any, value: Any) -> Any:
    """``value`` in ``current``'s type (an int for a float), or an error naming ``item``."""
    if current is None or value is None:
        return value
    if isinstance(current, bool) or isinstance(value, bool):
        if isinstance(current, bool) and isinstance(value, bool):
            return value
    elif isinstance(current, float) and isinstance(value, int | float):
        return float(value)
    elif isinstance(current, int) and isinstance(value, int):
        return value
    elif isinstance(current, str) and isinstance(value, str):
        return value
    elif isinstance(current, tuple | list) and isinstance(value, list):
        return tuple(value)
    raise RseInputError(
        f"--set {item!r}: expects {type(current).__name__} (now {current!r}), "
        f"got {type(value).__name__}"
    )


_SEEDS = (
    "seeds must be a count ≥ 1 or distinct seeds from 0 to 2**32 - 1 "
    "(--seeds 5; --seeds 3,4,5; one seed: --seeds 3,)"
)


#: the most seeds a count may ask for (``--seeds 5``: 0 … 4); a list may name any seeds
MAX_SEED_COUNT = 10_000


def _count(n: int, given: object) -> int:
    if not 0 < n <= MAX_SEED_COUNT:
        raise RseInputError(f"{_SEEDS}; a count is 1 … {MAX_SEED_COUNT:,}, got {given!r}")
    return n


def seed_list(seeds: int | str | Sequence[int]) -> list[int]:
    """Seeds as a count (``5``: 0 … 4), a comma-separated string (``"3,4,5"``; one seed
    with a trailing comma, ``"3,"``) or a sequence; a bad value is an :class:`RseInputError`."""
    try:
        if isinstance(seeds, str):
            s = seeds.strip().strip("[]")
            if "," in s:
                items = s.split(",")
                if items[-1].strip() == "":  # "3,": the one seed 3
                    items = items[:-1]
                out = [int(x) for x in items]
            else:
                out = list(range(_count(int(s), seeds)))
        elif isinstance(seeds, int):
            out = list(range(_count(seeds, seeds)))
        else:
            out = [int(x) for x in seeds]
    except RseInputError:
        raise
    except (TypeError, ValueError) as e:
        raise RseInputError(f"{_SEEDS}, got {seeds!r}") from e
    # numpy's legacy seeding (stable-baselines3's set_random_seed) takes < 2**32
    if not out or min(out) < 0 or max(out) >= 2**32 or len(set(out)) != len(out):
        raise RseInputError(f"{_SEEDS}, got {seeds!r}")
    return out


def seeds_text(seeds: Sequence[int]) -> str:
    """``seeds`` as ``--seeds`` reads them back (:func:`seed_list`): ``"3,4,5"``, and
    ``"3,"`` for one seed (``"3"`` alone is the count 0 … 2)."""
    text = ",".join(str(int(s)) for s in seeds)
    return text + "," if len(seeds) == 1 else text


__all__ = [
    "CONFIGS",
    "PROFILES",
    "RECORDER_VERSION",
    "SETTINGS_FIELDS",
    "Claim",
    "DDPGExperimentConfig",
    "ExperimentConfig",
    "RewardVariant",
    "StateModelSpec",
    "make_config",
    "seed_list",
    "seeds_text",
    "param",
]
