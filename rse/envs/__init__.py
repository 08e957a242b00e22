"""Environments of the paper, registered with gymnasium under the ``rse/`` namespace.

Each module of this package is one environment family and lists the ids it registers
in its ``REGISTRATION``; they are collected here, so a new environment's module needs no
edit of this file. Nothing here imports the learned-reward layer (tested).
"""

import pkgutil
from importlib import import_module

from gymnasium.envs.registration import register, registry


def _collect() -> dict[str, tuple[str, int]]:
    envs: dict[str, tuple[str, int]] = {}
    for info in pkgutil.iter_modules(__path__):
        module = import_module(f"{__name__}.{info.name}")
        for env_id, spec in getattr(module, "REGISTRATION", {}).items():
            if env_id in envs:
                raise RuntimeError(f"rse.envs.{info.name}: {env_id} is registered twice")
            envs[env_id] = spec
    return envs


#: Registered id → (entry point, episode length used by the paper).
ENVS = _collect()
#: Registered id → episode length.
ENV_IDS = {env_id: steps for env_id, (_, steps) in ENVS.items()}


def register_envs() -> None:
    """Register every environment id (idempotent)."""
    for env_id, (entry_point, steps) in ENVS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, max_episode_steps=steps)


__all__ = ["ENVS", "ENV_IDS", "register_envs"]
