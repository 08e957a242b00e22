"""Environments of the paper, registered with gymnasium under the ``rse/`` namespace."""

from gymnasium.envs.registration import register, registry

from rse.envs.reacher import ReacherFixedEnv

#: Registered id → episode length used by the paper.
ENV_IDS = {"rse/ReacherFixed-v0": 500}


def register_envs() -> None:
    """Register every environment id (idempotent)."""
    if "rse/ReacherFixed-v0" not in registry:
        register(
            id="rse/ReacherFixed-v0",
            entry_point="rse.envs.reacher:ReacherFixedEnv",
            max_episode_steps=ENV_IDS["rse/ReacherFixed-v0"],
        )


__all__ = ["ENV_IDS", "ReacherFixedEnv", "register_envs"]
