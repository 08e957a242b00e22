"""The methods :func:`rse.imitate` runs on a user's env, one function each: the paper's
Algorithm 1 (a state model's estimated reward, checked before an agent trains on it:
:func:`train_paper_reward`), the later state-only methods (:func:`train_gaifo`,
:func:`train_bco`; :mod:`rse.lfo`) and the controls at equal steps
(:func:`train_control`), with the agents, the reward check and the calibration of ψ's
scale they share."""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rse.agents import DDPGSettings
from rse.demos import Demos
from rse.errors import RseInputError
from rse.lfo import (
    DEFAULT_LFO,
    DISCRIMINATOR_FILE,
    DiscriminatorTrainer,
    GAIfOCallback,
    RelabelledReplayBuffer,
    TransitionDiscriminator,
    discriminator_reward,
    run_bco,
)
from rse.models import STATE_MODELS, StateModel, fit_state_model, load_state_model
from rse.rewards import (
    PSI,
    PSI_RANGE,
    PSI_WORST,
    EstimatedReward,
    EstimatedRewardWrapper,
    Termination,
    VecEstimatedReward,
)
from rse.stats import bootstrap_interval
from rse.store import ACTOR_FILE, MODEL_FILE, save_torch

#: the agents ``agent`` names (stable-baselines3's algorithms, and :data:`BATCHED`), and
#: the action spaces they take
AGENTS: dict[str, tuple[str, tuple[type, ...]]] = {
    "ddpg": ("DDPG", (gym.spaces.Box,)),
    "td3": ("TD3", (gym.spaces.Box,)),
    "sac": ("SAC", (gym.spaces.Box,)),
    "dqn": ("DQN", (gym.spaces.Discrete,)),
    "a2c": ("A2C", (gym.spaces.Box, gym.spaces.Discrete)),
    "ppo": ("PPO", (gym.spaces.Box, gym.spaces.Discrete)),
    "batched_ddpg": ("BatchedDDPG", (gym.spaces.Box,)),
}
#: :class:`rse.batched.BatchedDDPG` with stable-baselines3 DDPG's defaults as
#: ``agent="ddpg"`` runs it (:func:`batched_ddpg_settings`): the same algorithm in the
#: batched learner's float32 arithmetic, one agent here
BATCHED = "batched_ddpg"
#: the stable-baselines3 agents that learn from a replay (GAIfO relabels it)
OFF_POLICY = ("ddpg", "td3", "sac", "dqn")
#: DDPG's and TD3's exploration: Gaussian noise of this σ on actions scaled to [-1, 1],
#: a tenth of the half-range (stable-baselines3 adds none by default; RL Baselines3
#: Zoo's TD3 uses 0.1)
ACTION_NOISE = 0.1
#: the state models that learn from states alone (``fm`` and the GM with actions need
#: the demonstrations' actions; the frame models need stacked frames)
MODELS = ("gm", "ns", "lstm")
#: the later methods on the same state-only demonstrations (:mod:`rse.lfo`)
LFO_MODELS = ("gaifo", "bco")
#: the controls at equal steps: the agent on the env's own reward, and on zero reward
CONTROLS = ("env", "zero")
#: the agents' discount (stable-baselines3's default for every agent of :data:`AGENTS`),
#: also that of an absorbing state's value (:class:`rse.rewards.Termination`)
GAMMA = 0.99
#: BCO's hidden layers (its inverse dynamics model's and its policy's)
BCO_HIDDEN = (256, 256)
#: ψ whose scale :func:`calibrated_scale` can set (the others have an offset to choose)
CALIBRATED = ("tanh", "gaussian")
#: the first reset seed of ``rse imitate``'s evaluation episodes (:func:`evaluation_seeds`)
EVAL_SEED = 1_000


def evaluation_seeds(seed: int, episodes: int) -> list[int]:
    """The reset seeds of training seed ``seed``'s evaluation episodes: ``episodes``
    consecutive ones from ``EVAL_SEED + seed · episodes`` (seed 0: 1000 … 1004, seed 1:
    1005 … 1009 at 5 episodes), so that no two training seeds at the same
    ``eval_episodes`` play an evaluation episode alike, and seed 0's are those of
    before (``1000 + seed …``, where neighbouring seeds shared all but one).

    :param seed: the training seed (``rse imitate --seed``), ≥ 0.
    :param episodes: episodes per evaluation (``--eval-episodes``), ≥ 1.
    :returns: ``episodes`` reset seeds, the same at every evaluation of the run.
    """
    first = EVAL_SEED + seed * episodes
    return list(range(first, first + episodes))


#: how ψ's scale is calibrated (:func:`calibrated_scale`): on whose transitions the
#: median error puts ψ's argument at 1
SCALE_RULES = {
    "expert": "1 / median held-out error ** p",
    "random": "1 / median random-policy error ** p",
}
#: the rule :func:`rse.imitate` uses unless told: chosen on the book's classic control
#: page by the rule committed there before its last runs (``benchmarks/classic_control.py``,
#: ``SCALE_RULE_MIN_TASKS``), after the expert rule left Pendulum's reward flat
DEFAULT_SCALE_RULE = "random"


def calibrated_scale(psi: str, errors: np.ndarray) -> float:
    """The scale that puts ψ's argument at 1 for the median of ``errors``:
    ``scale · median(‖e‖)^p = 1`` (``p`` = 2 for the Gaussian ψ, else 1).

    On held-out expert transitions (rule ``"expert"``), a typical expert
    transition earns ``-tanh(1) ≈ -0.76`` (tanh) or ``exp(-1) ≈ 0.37`` (Gaussian), and
    transitions far from the demonstrations about ``-1`` or 0, which can leave the
    reward nearly flat away from them (:func:`flat_away`). On a uniformly random
    policy's transitions (rule ``"random"``, :data:`DEFAULT_SCALE_RULE`), a typical
    random transition earns ``ψ(-1)`` and the expert's, predicted better, earn more:
    the reward slopes over the whole range between the two.

    Args:
        psi: ``"tanh"`` or ``"gaussian"`` (:data:`CALIBRATED`).
        errors: ``(n,)``, the model's ``‖e‖`` on the rule's transitions.
    """
    if psi not in CALIBRATED:
        raise RseInputError(f"psi {psi!r} has no calibration rule; give --scale")
    median = float(np.median(np.asarray(errors, dtype=np.float64)))
    if not math.isfinite(median) or median <= 0:
        raise RseInputError(
            f"the median error is {median}: the model reproduces these transitions "
            "exactly, so no scale can be calibrated; give --scale"
        )
    return 1.0 / median ** PSI[psi][1]


def _random_policy_errors(run: Run, model: StateModel) -> np.ndarray:
    """The model's ``‖e‖`` ``(n,)`` on a uniformly random policy's episodes of the env
    (as many as the reward check plays, from other reset seeds than the check's)."""
    space = run.env.action_space
    space.seed(20_000 + run.seed)
    seeds = list(range(20_000 + run.seed, 20_000 + run.seed + len(run.eval_seeds)))
    episodes = _episodes(run.env, lambda _: space.sample(), seeds)
    windows, nexts, _ = episodes.transitions(history=max(model.history_length, 1))
    return model.prediction_error(windows, None, nexts)


def _episodes(env: gym.Env, policy, seeds: list[int]) -> Demos:
    """One episode of ``policy`` (observation → action) per reset seed, as ``Demos``."""
    states = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        episode, done = [np.array(obs, dtype=np.float32, copy=True)], False
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            episode.append(np.array(obs, dtype=np.float32, copy=True))
            done = terminated or truncated
        if len(episode) >= 2:
            states.append(np.stack(episode))
    return Demos.from_trajectories(states, source="rollouts")


def _per_step(reward: EstimatedReward, demos: Demos) -> dict[str, Any]:
    """The estimated reward per step of each episode: mean over episodes, its 95%
    bootstrap interval, and the per-episode values."""
    values = []
    for states in demos.states:
        one = Demos.from_trajectories([states])
        windows, nexts, _ = one.transitions(history=max(reward.history_length, 1))
        values.append(float(reward(windows, None, nexts).mean()))
    v = np.array(values)
    low, high = bootstrap_interval(v)
    return {"mean": float(v.mean()), "low": low, "high": high, "per_episode": values}


def reward_check(
    env: gym.Env, reward: EstimatedReward, heldout: Demos, episodes: int, seed: int
) -> dict[str, Any]:
    """The estimated reward per step on held-out expert episodes, a uniformly random
    policy and standing still (the zero action, or action 0 of a ``Discrete`` space;
    left out where the zero action is not in the space), ``expert_first``: whether the
    held-out expert earns more than each of the others by intervals that do not overlap,
    and, for an estimated reward, ``passes``: the pipeline's rule
    (:func:`rse.pipeline.reward_check.check_passes`: that, and a lead of 1% of ψ's
    range)."""
    space = env.action_space
    space.seed(seed)
    seeds = list(range(10_000 + seed, 10_000 + seed + episodes))
    cells = {"expert": _per_step(reward, heldout)}
    cells["random"] = _per_step(reward, _episodes(env, lambda _: space.sample(), seeds))
    still = 0 if isinstance(space, gym.spaces.Discrete) else np.zeros(space.shape, space.dtype)
    if space.contains(still):
        cells["still"] = _per_step(reward, _episodes(env, lambda _: still, seeds))
    others = [c for k, c in cells.items() if k != "expert"]
    cells["expert_first"] = bool(all(cells["expert"]["low"] > c["high"] for c in others))
    if isinstance(reward, EstimatedReward):  # the pipeline's rule (a discriminator has no ψ)
        from rse.pipeline.reward_check import check_passes

        cells["passes"] = check_passes(cells, reward.psi, reward.offset)
    return cells


def batched_ddpg_settings(
    net_arch: Sequence[int] | None, overrides: Mapping[str, Any] | None = None
) -> DDPGSettings:
    """stable-baselines3 DDPG's defaults (2.x: 400-300 layers initialized as
    ``nn.Linear`` is, learning rate 1e-3, batch 256, 100 uniform warm-up steps, τ 0.005,
    a gradient step per env step, replay 1M) in :class:`rse.agents.DDPGSettings`, with
    :data:`GAMMA`.

    :param net_arch: the hidden layers; ``None``: 400-300.
    :param overrides: settings of :data:`BATCHED_KWARGS` that replace the defaults
        (``--agent-kwargs``, checked by :func:`check_agent_kwargs`).
    """
    import stable_baselines3

    defaults = inspect.signature(stable_baselines3.DDPG.__init__).parameters
    arch = tuple(net_arch) if net_arch is not None else (400, 300)  # TD3Policy's default
    settings = DDPGSettings(
        net_arch=arch,
        final_layer_init=1 / math.sqrt(arch[-1]),  # nn.Linear's U(±1/√fan_in)
        **{
            f: defaults[f].default
            for f in (
                "buffer_size",
                "learning_rate",
                "batch_size",
                "tau",
                "learning_starts",
                "train_freq",
                "gradient_steps",
            )
        },
        gamma=GAMMA,
    )
    return dataclasses.replace(settings, **dict(overrides or {}))


def _agent_name(kind: str) -> str:
    if kind == BATCHED:
        return "rse.batched.BatchedDDPG (stable-baselines3 DDPG's defaults)"
    return f"stable-baselines3 {AGENTS[kind][0]}"


def _learn(
    run: Run,
    evaluate: _Evaluate,
    name: str,
    wrapper: Callable[[gym.Env], gym.Env] | None = None,
    vec_wrapper: Callable[[Any], Any] | None = None,
) -> Callable[[Path], None]:
    """Train ``run.kind`` for ``run.steps`` on ``run.make``'s env and evaluate it at
    ``run.due``: stable-baselines3's agents through their ``learn``, on a one-env VecEnv
    under ``vec_wrapper`` where given (else its env under ``wrapper``), :data:`BATCHED`
    through :func:`rse.batched.run_agents` on the env under ``wrapper``. The wrappers
    give the reward trained on; neither: the env's own. Returns what writes the trained
    agent into a results folder (:data:`AGENT_FILE`: SB3's ``.zip``; the batched
    learner's actor, :data:`ACTOR_FILE`)."""
    if run.kind != BATCHED:
        from stable_baselines3.common.env_util import make_vec_env

        inner = None if vec_wrapper is not None else wrapper
        venv = make_vec_env(run.make, n_envs=1, seed=run.seed, wrapper_class=inner)
        if vec_wrapper is not None:
            venv = vec_wrapper(venv)
        learner = _make_agent(run.kind, venv, run.seed, run.tensorboard, **run.agent_kwargs)
        learner.learn(run.steps, callback=evaluate.callback(), tb_log_name=name)
        evaluate.final(learner)
        venv.close()
        return lambda folder: learner.save(folder / AGENT_FILE)
    from rse.batched import BatchedDDPG, GaussianNoise, run_agents, to_env_action

    env = run.make() if wrapper is None else wrapper(run.make())
    space = env.action_space
    arch = run.agent_kwargs.get("policy_kwargs", {}).get("net_arch")
    overrides = {k: v for k, v in run.agent_kwargs.items() if k != "policy_kwargs"}
    act_dim = int(np.prod(space.shape))
    noise = GaussianNoise(act_dim, ACTION_NOISE)
    settings = batched_ddpg_settings(arch, overrides)
    agent = BatchedDDPG(env.observation_space.shape[0], act_dim, settings, [run.seed], noise)

    def act(obs: np.ndarray) -> np.ndarray:
        return to_env_action(space, agent.predict(np.asarray(obs)[None]))[0]

    def on_step(steps: int) -> None:
        if steps in run.due[1:]:
            evaluate.evaluate(act, steps)

    evaluate.evaluate(act, 0)
    run_agents(agent, [env], [run.seed], run.steps, on_step=on_step)
    env.close()
    return lambda folder: save_torch(agent.actor_state_dict(0), folder / ACTOR_FILE)


#: the trained agent in a results folder: stable-baselines3's ``.zip``
#: (:func:`rse.load_agent`), or the batched learner's actor (``ACTOR_FILE``)
AGENT_FILE = "agent.zip"

#: a policy of the reward check is paid "at ψ's worst" within this share of ψ's range
FLAT = 0.01


def flat_away(check: dict[str, Any], psi: str, offset: float = 0.0) -> list[str]:
    """The policies of a reward check (:func:`reward_check`) other than the expert that
    ψ (with ``offset``, :class:`rse.rewards.EstimatedReward`'s) pays within :data:`FLAT`
    of its range from its worst value per step, if that is all of them (else ``[]``):
    the reward is then nearly flat away from the demonstrations, and an agent gets
    little slope toward them until it nears their states."""
    worst = PSI_WORST[psi]
    if worst is None:
        return []
    best = float(PSI[psi][0](np.float64(offset)))
    others = {k: c["mean"] for k, c in check.items() if isinstance(c, dict) and k != "expert"}
    flat = [k for k, m in others.items() if abs(m - worst) <= FLAT * abs(best - worst)]
    return flat if others and len(flat) == len(others) else []


def _make_agent(agent: str, venv, seed: int, tensorboard: str | None, **kwargs: Any):
    import stable_baselines3
    from stable_baselines3.common.noise import NormalActionNoise

    if agent in ("ddpg", "td3"):  # SB3 adds it to actions scaled to [-1, 1]
        n = int(np.prod(venv.action_space.shape))
        kwargs.setdefault("action_noise", NormalActionNoise(np.zeros(n), np.full(n, ACTION_NOISE)))
    cls = getattr(stable_baselines3, AGENTS[agent][0])
    # ``verbose`` and ``device`` are the user's to set (--agent-kwargs); the others
    # rse's (:data:`RSE_SETS`)
    settings = {"verbose": 0, "device": "cpu", **kwargs}
    return cls("MlpPolicy", venv, seed=seed, gamma=GAMMA, tensorboard_log=tensorboard, **settings)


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
    :returns: the keyword arguments the agent is built with (:class:`Run`'s
        ``agent_kwargs``).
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
                _make_agent(kind, venv, 0, None, **{**merged, "verbose": 0})
        except Exception as e:  # noqa: BLE001  (whatever the agent raises: one line)
            raise RseInputError(
                f"--agent-kwargs {json.dumps(given)}: {cls.__name__} refuses it "
                f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else e!r})"
            ) from None
        finally:
            venv.close()
    return merged


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of a policy on the run's evaluation episodes (:func:`_returns`)."""

    #: the mean return on the env's own reward
    env_return: float
    #: the mean return on the learned reward (``None`` where there is none)
    estimated_return: float | None
    #: the mean number of steps of an episode
    mean_episode_length: float
    #: how many of the episodes the env terminated (rather than truncated at its limit)
    terminated_episodes: int


def _returns(
    act: Callable[[np.ndarray], np.ndarray],
    env: gym.Env,
    seeds: list[int],
    score: Callable[[np.ndarray, np.ndarray], float] | None = None,
) -> Evaluation:
    """The policy ``act`` on one episode per reset seed: its mean return on the env's own
    reward and on the learned one (``env`` is an :class:`EstimatedRewardWrapper`, its
    reward the estimated one and ``info["env_reward"]`` the env's, or, with ``score`` (a
    transition's learned reward), the env itself; ``None`` where there is neither), the
    episodes' mean length and how many ended by termination."""
    env_total, learned_total, lengths, terminations = [], [], [], 0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        done, r_env, r_learned, length = False, 0.0, 0.0, 0
        while not done:
            nxt, reward, terminated, truncated, info = env.step(act(obs))
            r_env += float(info.get("env_reward", reward))
            r_learned += float(reward) if score is None else score(obs, nxt)
            obs, done, length = nxt, terminated or truncated, length + 1
        env_total.append(r_env)
        learned_total.append(r_learned)
        lengths.append(length)
        terminations += bool(terminated)
    learned = None if score is None and "env_reward" not in info else float(np.mean(learned_total))
    return Evaluation(float(np.mean(env_total)), learned, float(np.mean(lengths)), terminations)


def _curve(rows: Sequence[tuple[int, Evaluation]]) -> dict[str, list]:
    """``result.json``'s curve: per evaluation its step, the env's and the learned
    reward's mean return, the episodes' mean length and how many terminated."""
    return {
        "steps": [steps for steps, _ in rows],
        "env_return": [e.env_return for _, e in rows],
        "estimated_return": [e.estimated_return for _, e in rows],
        "mean_episode_length": [e.mean_episode_length for _, e in rows],
        "terminated_episodes": [e.terminated_episodes for _, e in rows],
    }


def _ends(e: Evaluation, episodes: int) -> str:
    return (
        f"episodes of {e.mean_episode_length:.4g} steps on average, "
        f"{e.terminated_episodes} of {episodes} terminated"
    )


class _Evaluate:
    """The agent's evaluations at the due env steps (the first before training), and
    with ``tensorboard``, the env's and the estimated reward per step through
    stable-baselines3's logger (``reward/env``, ``reward/estimated``, ``eval/env_return``)."""

    def __init__(self, env, seeds, due, score=None, log=None) -> None:
        self.env, self.seeds, self.due, self.score = env, seeds, due, score
        self.rows: list[tuple[int, Evaluation]] = []
        self.log, self.start = log, time.perf_counter()

    def callback(self):
        from stable_baselines3.common.callbacks import BaseCallback

        outer = self

        class Evaluate(BaseCallback):
            def _on_training_start(self) -> None:
                outer._evaluate(self, 0)

            def _on_step(self) -> bool:
                for info in self.locals.get("infos", []):
                    for key, tag in (("env_reward", "env"), ("estimated_reward", "estimated")):
                        if key in info:
                            self.logger.record_mean(f"reward/{tag}", info[key])
                # the last one after training (:meth:`final`): of the agent as saved,
                # after the updates that follow the last env step
                if self.num_timesteps in outer.due[1:-1]:
                    outer._evaluate(self, self.num_timesteps)
                return True

        return Evaluate()

    def final(self, learner) -> None:
        """The last due evaluation, of ``learner`` (stable-baselines3's) as training left
        it: the agent that is saved."""
        if len(self.due) > 1:
            steps = self.due[-1]
            row = self.evaluate(lambda obs: learner.predict(obs, deterministic=True)[0], steps)
            learner.logger.record("eval/env_return", row.env_return)
            learner.logger.dump(steps)

    def _evaluate(self, cb, steps: int) -> None:
        def act(obs: np.ndarray) -> np.ndarray:
            return cb.model.predict(obs, deterministic=True)[0]

        row = self.evaluate(act, steps)
        cb.logger.record("eval/env_return", row.env_return)
        cb.logger.dump(steps)  # each evaluation at its own step, not at the next log

    def evaluate(self, act: Callable[[np.ndarray], np.ndarray], steps: int) -> Evaluation:
        """One evaluation of the policy ``act`` after ``steps`` env steps, kept in
        :attr:`rows` as ``(steps, evaluation)``."""
        row = _returns(act, self.env, self.seeds, self.score)
        self.rows.append((steps, row))
        if self.log is not None:  # one line per evaluation: a long run is not silent
            learned = (
                ""
                if row.estimated_return is None
                else f", learned reward's return {row.estimated_return:.4g}"
            )
            self.log(
                f"evaluation {len(self.rows)}/{len(self.due)} at step {steps:,}: the env's "
                f"return {row.env_return:.4g}{learned}; {_ends(row, len(self.seeds))} "
                f"({time.perf_counter() - self.start:,.0f} s)"
            )
        return row


class _TransitionScore:
    """A learned reward of transitions (GAIfO's discriminator) in the form
    :func:`reward_check` reads: ``(B, n, obs)`` windows and ``(B, obs)`` next states."""

    history_length = 1

    def __init__(self, discriminator) -> None:
        self.discriminator = discriminator

    def __call__(self, history: np.ndarray, action, next_state: np.ndarray) -> np.ndarray:
        return self.discriminator.predict(history[:, -1], next_state).astype(np.float64)


#: the reward check's other policies, as its verdict names them
CHECKED = {"random": "random play's", "still": "standing still's"}


def check_failures(check: dict[str, Any], psi: str | None = None, offset: float = 0.0) -> list[str]:
    """What fails in a reward check (:func:`reward_check`), one clause each, by the
    pipeline's rule (:func:`rse.pipeline.reward_check.check_passes`): the held-out
    expert's 95% interval not above random play's or standing still's, and, for a ψ
    reward, its mean not leading the higher of theirs by
    :data:`rse.pipeline.reward_check.CHECK_MARGIN` of ψ's range. Empty where it passes.

    :param check: the check's cells (``"expert"``, ``"random"``, maybe ``"still"``).
    :param psi: the reward's ψ (``None``: a reward without one, GAIfO's discriminator,
        judged on the intervals alone).
    :param offset: ψ's offset (:class:`rse.rewards.EstimatedReward`'s).
    """
    from rse.pipeline.reward_check import CHECK_MARGIN, psi_range

    expert = check["expert"]
    others = {k: check[k] for k in CHECKED if k in check}
    below = [CHECKED[k] for k, c in others.items() if not expert["low"] > c["high"]]
    failures = []
    if below:
        failures.append(
            "the held-out expert's 95% interval is "
            + (
                f"not above {below[0]}"
                if len(below) == 1
                else f"above neither {' nor '.join(below)}"
            )
        )
    if psi is not None:
        top = max(others, key=lambda k: others[k]["mean"])
        lead = expert["mean"] - others[top]["mean"]
        need = CHECK_MARGIN * psi_range(psi, offset, check["random"]["mean"])
        if lead < need:
            failures.append(
                f"its mean is {-lead:.3g} below {CHECKED[top]}"
                if lead < 0
                else f"its mean leads {CHECKED[top]} by {lead:.3g}, less than "
                f"{CHECK_MARGIN:.0%} of ψ's range ({need:.3g})"
            )
    return failures


def _check_line(check: dict[str, Any], psi: str | None = None, offset: float = 0.0) -> str:
    failures = check_failures(check, psi, offset)
    verdict = "the reward fails its check: " if psi is not None else ""
    return (
        "reward check, per step: "
        + ", ".join(f"{k} {v['mean']:.3f}" for k, v in check.items() if isinstance(v, dict))
        + (f" ({verdict}{'; '.join(failures)})" if failures else "")
    )


class _WarnOnce:
    """The warning at the first episode the env terminates, said once for all of a run's
    reward wrappers (the evaluation's and the agent's), naming imitate's options."""

    def __init__(self) -> None:
        self.said = False

    def __call__(self, reward: EstimatedReward) -> None:
        if self.said:
            return
        self.said = True
        warnings.warn(
            f"the env terminated an episode: the estimated reward (ψ={reward.psi}) is "
            f"{PSI_RANGE[reward.psi]}. Check that the agent is not rewarded for ending or "
            "prolonging episodes: --absorbing worst|best (an absorbing state at ψ's worst "
            "or best value) or --shift X (X added to every step's reward); rse.imitate's "
            "absorbing= and shift=",
            stacklevel=3,
        )


@dataclass(frozen=True)
class Run:
    """What every method's run of :func:`imitate` reads."""

    make: Callable[[], gym.Env]
    env: gym.Env
    kind: str
    fit_demos: Demos
    heldout: Demos
    steps: int
    seed: int
    eval_seeds: list[int]
    due: list[int]
    tensorboard: str | None
    agent_kwargs: dict[str, Any]
    log: Callable[[str], None]


def train_paper_reward(
    run: Run,
    model: str,
    psi: str,
    scale: float | None,
    model_file: str | os.PathLike | None,
    shift: float,
    absorbing: str | None,
    scale_rule: str = DEFAULT_SCALE_RULE,
) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """The paper's Algorithm 1: a state model, its reward checked, an agent trained on it
    (``scale`` ``None``: calibrated by ``scale_rule``, :data:`SCALE_RULES`)."""
    if model_file is not None:
        state_model: StateModel = load_state_model(model_file)
        if state_model.uses_action:
            raise RseInputError(
                f"{model_file}: a {state_model.kind} model reads actions, which state-only "
                "demonstrations do not have"
            )
        shape = run.env.observation_space.shape
        if int(np.prod(shape)) != state_model.state_dim:
            raise RseInputError(
                f"{model_file}: the {state_model.kind} model was fitted on states of size "
                f"{state_model.state_dim}; this env's observations have shape {shape}"
            )
    else:
        epochs = STATE_MODELS[model][1]["epochs"]
        run.log(f"fitting {model} on {run.fit_demos.n_episodes} episodes ({epochs} epochs)")
        state_model = fit_state_model(model, run.fit_demos, seed=run.seed, progress=False)
    windows, nexts, _ = run.heldout.transitions(history=max(state_model.history_length, 1))
    errors = state_model.prediction_error(windows, None, nexts)
    rule = "given"
    if scale is None:
        on = errors if scale_rule == "expert" else _random_policy_errors(run, state_model)
        scale, rule = calibrated_scale(psi, on), SCALE_RULES[scale_rule]
    reward = EstimatedReward(state_model, psi=psi, scale=scale)
    termination = Termination.of_psi(reward, absorbing, shift, GAMMA)
    once = _WarnOnce()  # one warning for the evaluation's wrapper and the agent's
    # checks the model against the env
    wrapped = EstimatedRewardWrapper(run.make(), reward, termination=termination, warn=once)
    treated = (
        f"; at a termination an absorbing state at ψ's {absorbing}: r_abs "
        f"{termination.absorbing:+.3g} per step, paid at the terminal step as "
        f"γ·r_abs/(1 − γ) = {termination.at_termination:+.3g}"
        if absorbing
        else ""
    ) + (f"; every step shifted by {shift:+g}" if shift else "")
    run.log(f"reward: ψ={psi}, scale {scale:.4g} ({rule}), rewards {PSI_RANGE[psi]}{treated}")
    check = reward_check(run.env, reward, run.heldout, len(run.eval_seeds), run.seed)
    run.log(_check_line(check, reward.psi, reward.offset))
    flat = flat_away(check, reward.psi, reward.offset)
    if flat:
        warnings.warn(
            f"the estimated reward is nearly flat away from the demonstrations: it pays "
            f"{' and '.join(flat)} within {FLAT:.0%} of ψ's worst per step, so an agent gets "
            "little slope toward the expert until it nears its states; a smaller --scale "
            f"(now {scale:.4g}) widens it"
            + (", as --scale-rule random may" if rule == SCALE_RULES["expert"] else ""),
            stacklevel=2,
        )

    evaluate = _Evaluate(wrapped, run.eval_seeds, run.due, log=run.log)
    save_agent = _learn(
        run,
        evaluate,
        f"{model}-seed{run.seed}",
        # the batched learner's one env computes the reward at each of its steps;
        # stable-baselines3's VecEnv, on the VecEnv's steps
        wrapper=lambda env: EstimatedRewardWrapper(env, reward, termination=termination, warn=once),
        vec_wrapper=lambda venv: VecEstimatedReward(
            venv, reward, termination=termination, warn=once
        ),
    )
    result = {
        "model": model if model_file is None else f"{state_model.kind} from {model_file}",
        "agent": _agent_name(run.kind),
        "psi": psi,
        "scale": float(scale),
        "scale_rule": rule,
        "termination": {
            "shift": termination.shift,
            "absorbing": absorbing,
            # r_abs, the absorbing state's reward per step (shift included), and what
            # the terminal step pays on top of its reward, γ·r_abs/(1 − γ): both as logged
            "absorbing_reward": termination.absorbing,
            "gamma": termination.gamma,
            "at_termination": termination.at_termination,
        },
        "median_held_out_error": float(np.median(errors)),
        **_curve(evaluate.rows),
        "reward_check": check,
    }

    def save(folder: Path) -> None:
        state_model.save(folder / MODEL_FILE)
        save_agent(folder)

    return result, save


def _state_pairs(demos: Demos) -> tuple[np.ndarray, np.ndarray]:
    """The demonstrations' transitions as ``(N, obs_dim)`` ``s`` and ``s′`` (states only)."""
    windows, nexts, _ = demos.transitions()
    return windows[:, -1].reshape(len(windows), -1), nexts.reshape(len(nexts), -1)


class _ZeroReward(gym.Wrapper):
    """Zero reward at every step; the env's in ``info["env_reward"]``."""

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, 0.0, terminated, truncated, {**info, "env_reward": reward}


def train_control(run: Run, which: str) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """The same agent at the same steps on the env's own reward (``"env"``: what the
    estimated reward stands in for) or on zero reward (``"zero"``: what the agent does
    with no reward at all)."""
    evaluate = _Evaluate(run.make(), run.eval_seeds, run.due, log=run.log)
    zero = _ZeroReward if which == "zero" else None
    save_agent = _learn(run, evaluate, f"{which}-seed{run.seed}", wrapper=zero)
    result = {
        "model": which,
        "agent": _agent_name(run.kind),
        "reward": "the env's own" if which == "env" else "zero at every step",
        **_curve(evaluate.rows),  # estimated_return: None (there is no learned reward)
        "reward_check": None,
    }
    return result, save_agent


class _WarnAtTermination(gym.Wrapper):
    """Says once, at the first episode the env terminates (not truncates), what GAIfO's
    logit pays there: transitions the discriminator takes for the agent's score below
    0, so ending early can pay (Kostrikov et al. 2019, §4.1)."""

    warned = False

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        out = self.env.step(action)
        if out[2] and not self.warned:
            self.warned = True
            warnings.warn(
                "the env terminated an episode: GAIfO's reward, the discriminator's logit, "
                "is below 0 on transitions it takes for the agent's, so ending episodes "
                "early can pay; the paper's rewards can treat this (--absorbing)",
                stacklevel=2,
            )
        return out


def train_gaifo(run: Run) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """GAIfO (:mod:`rse.lfo`): the agent's replay relabelled by a discriminator trained
    beside it; its reward checked at the end as the paper's are before training."""
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env

    lfo = DEFAULT_LFO
    obs, nxt = _state_pairs(run.fit_demos)
    torch.manual_seed(run.seed)
    disc = TransitionDiscriminator(obs.shape[1], lfo.disc_hidden)
    trainer = DiscriminatorTrainer(disc, obs, nxt, lfo, run.seed)
    venv = make_vec_env(run.make, n_envs=1, seed=run.seed, wrapper_class=_WarnAtTermination)
    learner = _make_agent(
        run.kind,
        venv,
        run.seed,
        run.tensorboard,
        replay_buffer_class=RelabelledReplayBuffer,
        replay_buffer_kwargs={"reward_fn": discriminator_reward(disc)},
        **run.agent_kwargs,
    )
    gaifo = GAIfOCallback(trainer, learner.learning_starts)

    def score(o: np.ndarray, n: np.ndarray) -> float:
        return float(disc.predict(np.asarray(o)[None], np.asarray(n)[None])[0])

    evaluate = _Evaluate(run.make(), run.eval_seeds, run.due, score, log=run.log)
    callbacks = CallbackList([evaluate.callback(), gaifo])
    learner.learn(run.steps, callback=callbacks, tb_log_name=f"gaifo-seed{run.seed}")
    evaluate.final(learner)
    venv.close()
    check = reward_check(
        run.env, _TransitionScore(disc), run.heldout, len(run.eval_seeds), run.seed
    )
    run.log("GAIfO's discriminator at the end, " + _check_line(check))
    result = {
        "model": "gaifo",
        "agent": f"stable-baselines3 {AGENTS[run.kind][0]}, GAIfO (rse.lfo)",
        "reward": "the discriminator's logit log D - log(1 - D)",
        **_curve(evaluate.rows),
        "reward_check": check,
        "discriminator": gaifo.history,
    }

    def save(folder: Path) -> None:
        save_torch(disc.state_dict(), folder / DISCRIMINATOR_FILE)
        learner.save(folder / AGENT_FILE)

    return result, save


def train_bco(run: Run) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """BCO(α) (:func:`rse.lfo.run_bco`) on the env with its actions rescaled to [-1, 1]
    (the inverse dynamics model's and the cloned policy's tanh range)."""

    def make_scaled() -> gym.Env:
        return gym.wrappers.RescaleAction(run.make(), -1.0, 1.0)

    obs, nxt = _state_pairs(run.fit_demos)
    scaled = make_scaled()
    evaluations: list[Evaluation] = []  # one per row of run_bco's curve, in its order

    def evaluate(act: Callable[[np.ndarray], np.ndarray]) -> float:
        evaluations.append(_returns(act, scaled, run.eval_seeds))
        return evaluations[-1].env_return

    limit = getattr(scaled.spec, "max_episode_steps", None) or 1
    rows, extras = run_bco(
        make_scaled,
        obs,
        nxt,
        run.steps,
        evaluate,
        BCO_HIDDEN,
        DEFAULT_LFO,
        run.seed,
        limit,
    )
    run.log(
        f"BCO: {extras['bco_rounds']} rounds after {extras['bco_pre_steps']} steps of exploration"
    )
    result = {
        "model": "bco",
        "agent": f"BCO(alpha) (rse.lfo), hidden layers {list(BCO_HIDDEN)}, actions in [-1, 1]",
        **_curve([(r[1], e) for r, e in zip(rows, evaluations, strict=True)]),
        "reward_check": None,
        **extras,
    }
    return result, lambda folder: None
