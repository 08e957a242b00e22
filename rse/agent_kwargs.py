"""``--agent-kwargs`` (``rse.imitate``'s ``agent_kwargs``): parsed from its JSON and
checked against the agent it is for before anything is fitted or trained, one line
naming the argument and why where it is refused."""

from __future__ import annotations

import inspect
import json
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym

from rse.agents import ACTION_NOISE, AGENTS, BATCHED, GAMMA, NamedAgent, make_agent
from rse.errors import RseInputError

#: the agents' constructor arguments that rse sets itself, refused in ``--agent-kwargs``
#: with why (``verbose`` and ``device`` are the user's; ``policy_kwargs`` is merged with
#: ``--net-arch``)
RSE_SETS: dict[str, str] = {
    "policy": "rse trains an MlpPolicy",
    "env": "rse makes the env (the positional ENV_ID)",
    "seed": "--seed sets it",
    "gamma": f"rse sets γ = {GAMMA}, also the discount of an absorbing state's value (--absorbing)",
    "tensorboard_log": "--tensorboard sets it",
    "_init_setup_model": "rse builds the agent to train it",
    "action_noise": "a noise object, which JSON cannot give (rse gives DDPG and TD3 Gaussian "
    f"noise of σ {ACTION_NOISE} of the half-range)",
}
#: what GAIfO sets on its agent besides (its replay relabelled by the discriminator)
GAIFO_SETS = ("replay_buffer_class", "replay_buffer_kwargs")
#: the settings of :data:`BATCHED` that ``--agent-kwargs`` may change, with the least
#: value of each (it updates after every env step: no ``train_freq``; no ``verbose``: it
#: logs one line per evaluation)
BATCHED_KWARGS: dict[str, tuple[type, float]] = {
    "buffer_size": (int, 1),
    "learning_rate": (float, 0.0),
    "batch_size": (int, 1),
    "tau": (float, 0.0),
    "learning_starts": (int, 0),
    "gradient_steps": (int, 1),
}


def parse_agent_kwargs(text: str) -> dict[str, Any]:
    """``--agent-kwargs``'s JSON object (``'{"learning_rate": 3e-4, "verbose": 1}'``).

    :param text: the option's value.
    :returns: the keyword arguments, to be checked by :func:`check_agent_kwargs`.
    :raises RseInputError: not valid JSON (NaN and Infinity included), or not an object.
    """

    def no_constant(name: str) -> None:
        raise ValueError(f"{name} is not a finite number")

    try:
        value = json.loads(text, parse_constant=no_constant)
    except ValueError as e:  # json.JSONDecodeError is one
        raise RseInputError(f"--agent-kwargs {text!r}: not valid JSON ({e})") from None
    if not isinstance(value, dict):
        raise RseInputError(
            f"--agent-kwargs {text!r}: not a JSON object of keyword arguments "
            f"(e.g. '{{\"learning_rate\": 3e-4}}'), but {type(value).__name__} {value!r}"
        )
    return value


def _accepted(fn: Callable, skip: Sequence[str]) -> list[str]:
    params = inspect.signature(fn).parameters.values()
    return [
        p.name
        for p in params
        if p.name not in ("self", *skip) and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    ]


def check_agent_kwargs(
    kind: str,
    kwargs: Mapping[str, Any] | None,
    *,
    model: str,
    net_arch: Sequence[int] | None = None,
    make: Callable[[], gym.Env] | None = None,
) -> dict[str, Any]:
    """``--agent-kwargs`` checked before anything is fitted or trained, and merged with
    ``--net-arch``: keyword arguments of the stable-baselines3 agent's constructor (every
    key one its ``__init__`` takes, ``policy_kwargs``' keys its policy's, none of
    :data:`RSE_SETS`, none of GAIfO's replay's with ``model="gaifo"``, values JSON: they
    are recorded in ``result.json``), or for :data:`BATCHED` the settings of
    :data:`BATCHED_KWARGS`. With ``make``, the stable-baselines3 agent is also built once
    on that env, so that a value it refuses is refused here.

    :param kind: the agent (:data:`AGENTS`; ``"bco"`` takes none).
    :param kwargs: the user's keyword arguments (``None``: none).
    :param model: the method (``"gaifo"`` sets the replay).
    :param net_arch: ``--net-arch``'s layers, put in ``policy_kwargs["net_arch"]``.
    :param make: the env's factory, for the trial build (``None``: no trial build).
    :returns: the keyword arguments the agent is built with
        (:class:`rse.own_task_methods.Run`'s ``agent_kwargs``).
    :raises RseInputError: one line naming the argument and why.
    """
    given = dict(kwargs or {})
    if any(not isinstance(k, str) for k in given):
        raise RseInputError(f"--agent-kwargs: keys must be argument names, got {list(given)!r}")
    for key, value in given.items():
        try:
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError):
            raise RseInputError(
                f"--agent-kwargs {key}={value!r}: not a JSON value (numbers, strings, lists, "
                "objects; result.json records them)"
            ) from None
    if kind == "bco":
        if given:
            raise RseInputError(
                f"--agent-kwargs {json.dumps(given)}: bco trains no stable-baselines3 agent"
            )
        return {}
    policy_kwargs = given.get("policy_kwargs", {})
    if not isinstance(policy_kwargs, dict):
        raise RseInputError(
            f"--agent-kwargs policy_kwargs={policy_kwargs!r}: must be an object of the "
            "policy's keyword arguments"
        )
    if net_arch is not None and "net_arch" in policy_kwargs:
        raise RseInputError(
            f"--agent-kwargs policy_kwargs.net_arch={policy_kwargs['net_arch']!r}: --net-arch "
            f"{' '.join(map(str, net_arch))} sets it too; give it once"
        )
    if kind == BATCHED:
        for key, value in given.items():
            if key not in BATCHED_KWARGS:
                raise RseInputError(
                    f"--agent-kwargs {key}: {BATCHED} takes only {', '.join(BATCHED_KWARGS)} "
                    "(its layers: --net-arch)"
                )
            typ, least = BATCHED_KWARGS[key]
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if typ is int:
                ok, need = number and isinstance(value, int) and value >= least, f"≥ {least:g}"
            else:
                ok, need = number and value > least, f"> {least:g}"
            if key == "tau":
                ok, need = ok and value <= 1, "in (0, 1]"
            if not ok:
                what = "an integer" if typ is int else "a number"
                raise RseInputError(f"--agent-kwargs {key}={value!r}: must be {what} {need}")
        if net_arch is not None:
            return {**given, "policy_kwargs": {"net_arch": list(net_arch)}}
        return given
    import stable_baselines3

    cls = getattr(stable_baselines3, AGENTS[kind][0])
    takes = _accepted(cls.__init__, ())
    for key in given:
        if key not in takes:
            raise RseInputError(
                f"--agent-kwargs {key}: {cls.__name__} takes no such argument (it takes "
                f"{', '.join(k for k in takes if k not in RSE_SETS)})"
            )
        if key in RSE_SETS:
            raise RseInputError(f"--agent-kwargs {key}: {RSE_SETS[key]}")
        if model == "gaifo" and key in GAIFO_SETS:
            raise RseInputError(
                f"--agent-kwargs {key}: GAIfO sets it (its replay, relabelled by the discriminator)"
            )
    policy = cls.policy_aliases["MlpPolicy"]
    policy_takes = _accepted(policy.__init__, ("observation_space", "action_space", "lr_schedule"))
    for key in policy_kwargs:
        if key not in policy_takes:
            raise RseInputError(
                f"--agent-kwargs policy_kwargs.{key}: {policy.__name__} takes no such "
                f"argument (it takes {', '.join(policy_takes)})"
            )
    merged = dict(given)
    if net_arch is not None:
        merged["policy_kwargs"] = {**policy_kwargs, "net_arch": list(net_arch)}
    if given and make is not None:  # what the agent itself refuses, before any fit
        from stable_baselines3.common.env_util import make_vec_env

        venv = make_vec_env(make, n_envs=1, seed=0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # said again when the agent is built
                make_agent(venv, NamedAgent(kind, {**merged, "verbose": 0}), 0)
        except Exception as e:  # noqa: BLE001  (whatever the agent raises: one line)
            raise RseInputError(
                f"--agent-kwargs {json.dumps(given)}: {cls.__name__} refuses it "
                f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else e!r})"
            ) from None
        finally:
            venv.close()
    return merged
