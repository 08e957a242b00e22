"""From state-only demonstrations of your own task to a trained agent, in one call:
``rse.imitate(env_id, demos, ...)`` or ``python -m rse imitate ENV_ID --demos FILE``.

The steps are the paper's (Algorithm 1) on any gymnasium env with a ``Box``
observation: fit a state model to the demonstrations (or load one), check the estimated
reward on held-out demonstrations, a random policy and standing still before anything
trains on it, train an agent (stable-baselines3's, or the batched DDPG learner) on the
estimated reward alone, and evaluate it on the env's own reward. Everything lands in
one folder, written atomically (:func:`rse.atomic_write.building`): ``result.json``,
``provenance.json``, ``model.pt``, the trained agent (``agent.zip``, stable-baselines3's;
the batched learner's actor in ``actor.pt``) and ``curve.png``; :func:`load_reward` and
:func:`load_agent` rebuild what was trained.

**ψ's scale.** The experiments' configs keep the paper's constants. On a new task the
scale decides whether the reward is flat, so by default it is calibrated by one stated
rule (:func:`calibrated_scale`): ψ's argument is 1 at the model's median error on a
uniformly random policy's transitions of the env (``scale_rule="random"``,
:data:`rse.imitate_reward.DEFAULT_SCALE_RULE`), or on the held-out demonstrations'
(``"expert"``, which left Pendulum's reward flat on the book's classic control page).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rse.agent_kwargs import check_agent_kwargs
from rse.agents import AGENTS, BATCHED, OFF_POLICY
from rse.atomic_write import building, write_json
from rse.demos import Demos
from rse.errors import RseInputError
from rse.imitate_evaluation import evaluation_seeds
from rse.imitate_reward import (
    CALIBRATED,
    DEFAULT_SCALE_RULE,
    SCALE_RULES,
    calibrated_scale,
    reward_check,
)
from rse.models import load_state_model
from rse.own_task_methods import (
    AGENT_FILE,
    BCO_HIDDEN,
    CONTROLS,
    LFO_MODELS,
    MODELS,
    Run,
    train_bco,
    train_control,
    train_gaifo,
    train_paper_reward,
)
from rse.rewards import PSI, EstimatedReward, Termination, check_absorbing
from rse.store import process_commit, provenance
from rse.store_layout import MODEL_FILE

__all__ = [
    "AGENTS",
    "load_agent",
    "load_reward",
    "MODELS",
    "LFO_MODELS",
    "CONTROLS",
    "calibrated_scale",
    "imitate",
    "reward_check",
]

#: the prefix of ``demos`` that names a Minari dataset on this machine (``minari:ID``)
MINARI = "minari:"


def _figure(result: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.subplots()
    ax.plot(result["steps"], result["env_return"], marker="o", label="the env's return")
    ax.set_xlabel("agent steps")
    ax.set_ylabel("the env's own return")
    twin = ax.twinx()
    twin.plot(result["steps"], result["estimated_return"], color="grey", ls="--", label="estimated")
    twin.set_ylabel("estimated reward's return", color="grey")
    ax.set_title(f"{result['env_id']}: {result['agent']} on the {result['model']} reward")
    fig.savefig(path, dpi=110)


def env_factory(
    env: str | Callable[[], gym.Env], imports: Sequence[str] = ()
) -> tuple[str, Callable[[], gym.Env]]:
    """``(name, make)`` of the env to imitate on: a registered gymnasium id, gymnasium's
    ``"module:EnvId"`` (the module imported first, as ``gym.make`` does, so that it
    registers its ids), or a function that builds the env (its ``__name__`` names it).
    ``imports``: modules to import first (``--import mytask``: one that registers ids).

    Raises:
        RseInputError: a module that does not import; an id nobody registered.
    """
    import importlib

    import rse  # noqa: F401  (registers the package's ids)

    for module in imports:
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise RseInputError(f"--import {module}: cannot import it ({e})") from None
    if callable(env):
        return getattr(env, "__name__", type(env).__name__), env
    if not isinstance(env, str):
        raise RseInputError(f"env must be a gymnasium id or a function making one, got {env!r}")
    module, _, name = env.rpartition(":")
    if module:
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise RseInputError(f"{env}: cannot import module {module!r} ({e})") from None
    if name not in gym.registry:
        hint = "" if module else " (an env of your own: MODULE:ID, or --import MODULE)"
        raise RseInputError(f"unknown environment id {name!r}{hint}")
    return env, lambda: gym.make(name)


def imitate(
    env_id: str | Callable[[], gym.Env],
    demos: Demos | str | os.PathLike,
    *,
    results: str | os.PathLike,
    model: str = "ns",
    agent: str = "auto",
    steps: int = 20_000,
    seed: int = 0,
    psi: str = "tanh",
    scale: float | None = None,
    scale_rule: str | None = None,
    model_file: str | os.PathLike | None = None,
    evaluations: int = 10,
    eval_episodes: int = 5,
    held_out: float = 0.1,
    flatten: bool = False,
    shift: float = 0.0,
    absorbing: str | None = None,
    tensorboard: str | os.PathLike | None = None,
    net_arch: Sequence[int] | None = None,
    agent_kwargs: Mapping[str, Any] | None = None,
    imports: Sequence[str] = (),
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Fit (or load) a state model of ``demos``, check its reward, train an agent on it
    and evaluate it on ``env_id``'s own reward; the result is also written under
    ``results`` (see the module docstring). With ``model`` ``"gaifo"`` or ``"bco"``, the
    same on the same demonstrations with a method after the paper's (:mod:`rse.lfo`).

    Args:
        env_id: the env (:func:`env_factory`: a registered gymnasium id, ``"module:Id"``
            or a function that makes the env) with a ``Box`` observation (a ``Dict`` one
            with ``flatten=True``: gymnasium's ``FlattenObservation``).
        demos: state-only demonstrations: ``Demos``, a ``.npz`` of :meth:`Demos.save`, or
            ``"minari:ID"``, a Minari dataset on this machine (:meth:`Demos.from_minari`;
            with ``flatten``, its structured observations flattened).
        results: the folder to write (replaced if it exists).
        model: a state model that reads states alone (:data:`MODELS`), or a later
            method (:data:`LFO_MODELS`): ``"gaifo"``, the agent rewarded by a
            discriminator of expert and agent transitions trained beside it (an
            off-policy ``agent``; its logit has no sign of its own, but once the
            discriminator tells the agent's transitions apart they score below 0, so on
            an env that terminates, ending early can pay); ``"bco"``, BCO(α) (``Box``
            actions; ``agent`` must be ``"auto"``: it is its own learner, evaluated
            after each of its rounds); or a
            control (:data:`CONTROLS`): ``"env"``, the agent on the env's own reward,
            ``"zero"``, on zero reward (the demonstrations are then only split).
        agent: a stable-baselines3 algorithm (:data:`AGENTS`; DDPG and TD3 explore with
            Gaussian noise of :data:`ACTION_NOISE` of the action range), or
            ``"batched_ddpg"``: the same DDPG in :class:`rse.batched.BatchedDDPG`
            (:func:`rse.agents.batched_ddpg_settings`; no TensorBoard);
            ``"auto"``: TD3 for a ``Box`` action, DQN for a ``Discrete`` one.
        steps: the agent's env steps (BCO's exploration included).
        psi: ψ of the estimated reward (``rse.rewards.PSI``).
        scale: ψ's scale; ``None``: :func:`calibrated_scale` by ``scale_rule``.
        scale_rule: whose median error puts ψ's argument at 1
            (:data:`rse.imitate_reward.SCALE_RULES`): ``"random"``, a uniformly
            random policy's on the env, or ``"expert"``, the held-out demonstrations';
            ``None``: :data:`rse.imitate_reward.DEFAULT_SCALE_RULE` where a scale is
            calibrated.
        model_file: a model saved by ``StateModel.save`` (or ``rse fit``) instead of
            fitting one.
        evaluations: evaluations of the agent, evenly spaced, the first before training.
        eval_episodes: episodes per evaluation and per policy of the reward check.
        held_out: the share of demonstration episodes kept out of the fit for the
            reward check and the calibration (at least one, where there are two or more).
        shift, absorbing: what a terminating env's episodes pay
            (:class:`rse.rewards.Termination`): a constant added to every step's reward,
            and ``"worst"`` or ``"best"``: an absorbing state at ψ's worst or best value.
        tensorboard: a folder for stable-baselines3's TensorBoard logs (the env's and
            the estimated reward per step, each evaluation's return); needs the
            ``tensorboard`` extra.
        net_arch: the agent's hidden layers (its actor's and critic's), e.g. ``(64, 64)``;
            ``None``: stable-baselines3's default for the agent.
        agent_kwargs: keyword arguments of the stable-baselines3 agent's constructor
            (``--agent-kwargs '{"learning_rate": 3e-4, "learning_starts": 1000,
            "verbose": 1}'``), checked before anything is fitted
            (:func:`rse.agent_kwargs.check_agent_kwargs`: arguments its ``__init__``
            takes, not those rse sets, :data:`rse.agent_kwargs.RSE_SETS`), and
            recorded in ``result.json``; for ``"batched_ddpg"`` the settings of
            :data:`rse.agent_kwargs.BATCHED_KWARGS`.
        imports: modules to import first (:func:`env_factory`).
        log: where the progress lines go (one per evaluation).

    Returns:
        The stored result: ``steps`` and ``env_return`` (the env's mean return at each
        evaluation), ``estimated_return`` (the learned reward's return on the same
        episodes; for GAIfO the discriminator's of that moment; ``None`` for BCO, which
        has no reward), ``mean_episode_length`` and ``terminated_episodes`` (at each
        evaluation, the episodes' mean number of steps and how many the env terminated
        rather than truncated: whether a return came from ending episodes early),
        ``eval_seeds`` (the evaluation episodes' reset seeds,
        :func:`rse.imitate_evaluation.evaluation_seeds`: no two seeds share one),
        ``scale`` and how it was set, the reward check, and the settings.
    """
    start = time.time()
    process_commit()  # the code that runs: read as the run starts, not as it ends
    if agent != "auto" and agent not in AGENTS:
        raise RseInputError(f"unknown agent {agent!r}; known: auto, {', '.join(AGENTS)}")
    known = MODELS + LFO_MODELS + CONTROLS
    if model not in known:
        raise RseInputError(f"model {model!r} does not learn from states alone; one of {known}")
    if model not in MODELS and model_file is not None:
        raise RseInputError(f"--model-file is a state model's; {model} has none")
    if model == "bco" and agent != "auto":
        raise RseInputError(f"bco is its own learner; --agent {agent} does not apply")
    if model == "gaifo" and agent not in ("auto", *OFF_POLICY):
        raise RseInputError(
            f"gaifo relabels a stable-baselines3 replay: --agent one of {', '.join(OFF_POLICY)}"
        )
    if agent == BATCHED and tensorboard is not None:
        raise RseInputError(f"--tensorboard logs through stable-baselines3; {BATCHED} does not")
    if model not in MODELS and (shift != 0 or absorbing is not None):
        raise RseInputError(f"--shift and --absorbing treat the paper's ψ rewards, not {model}")
    if model not in MODELS and (psi != "tanh" or scale is not None):
        raise RseInputError(f"--psi and --scale shape the paper's ψ rewards; {model} has none")
    if model == "bco" and (net_arch is not None or tensorboard is not None):
        raise RseInputError(
            f"bco trains no stable-baselines3 agent: its layers are {list(BCO_HIDDEN)}, "
            "and it logs nothing to TensorBoard"
        )
    if psi not in PSI:
        raise RseInputError(f"unknown psi {psi!r}; known: {', '.join(PSI)}")
    if scale_rule is not None and scale_rule not in SCALE_RULES:
        raise RseInputError(f"unknown scale rule {scale_rule!r}; known: {', '.join(SCALE_RULES)}")
    if scale_rule is not None and (scale is not None or model not in MODELS):
        raise RseInputError("--scale-rule calibrates a paper's ψ reward whose --scale is not given")
    if model in MODELS:
        check_absorbing(psi, absorbing)
        if scale is None and psi not in CALIBRATED:
            raise RseInputError(f"psi {psi!r} has no calibration rule; give --scale")
        if scale is not None and not (isinstance(scale, (int, float)) and 0 < scale < math.inf):
            raise RseInputError(
                f"scale must be a finite number > 0 (β, γ or 1/2σ² of the paper: 0 pays "
                f"every transition alike, below 0 pays the expert least), got {scale!r}"
            )
    for name, value, low in (("steps", steps, 1), ("evaluations", evaluations, 2)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise RseInputError(f"{name} must be an integer ≥ {low}, got {value!r}")
    if evaluations > steps + 1:
        raise RseInputError(
            f"evaluations ({evaluations}) must be at most steps + 1 ({steps + 1}): one "
            "evaluation at most per step of training"
        )
    if not isinstance(eval_episodes, int) or eval_episodes < 1:
        raise RseInputError(f"eval_episodes must be an integer ≥ 1, got {eval_episodes!r}")
    if not 0 <= seed < 2**32:
        raise RseInputError(f"seed must be from 0 to 2**32 - 1, got {seed}")
    if not 0 < held_out < 1:
        raise RseInputError(f"held_out must be a share in (0, 1), got {held_out}")
    if net_arch is not None:
        net_arch = list(net_arch)
        if not net_arch or any(
            isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in net_arch
        ):
            raise RseInputError(f"net_arch must be positive layer sizes, got {net_arch!r}")
    if tensorboard is not None:
        try:
            import tensorboard as _  # noqa: F401
        except ImportError as e:
            raise RseInputError(
                "--tensorboard needs the tensorboard package (pip install 'rse[tensorboard]')"
            ) from e
        tensorboard = str(tensorboard)
    env_id, make_base = env_factory(env_id, imports)

    def make() -> gym.Env:
        env = make_base()
        space = env.observation_space
        if isinstance(space, gym.spaces.Dict | gym.spaces.Tuple):
            if not flatten:
                names = space.spaces if isinstance(space, gym.spaces.Dict) else range(len(space))
                keys = ", ".join(map(str, names))
                raise RseInputError(
                    f"{env_id}: {type(space).__name__} observations (keys {keys}); flatten "
                    "them with --flatten (gymnasium's FlattenObservation) or give a Box env"
                )
            env = gym.wrappers.FlattenObservation(env)
        if not isinstance(env.observation_space, gym.spaces.Box):
            raise RseInputError(
                f"{env_id}: observations must be a Box, got {type(env.observation_space).__name__}"
            )
        return env

    env = make()
    kind = agent
    if agent == "auto":
        kind = "dqn" if isinstance(env.action_space, gym.spaces.Discrete) else "td3"
    if model == "bco":
        kind = "bco"
        if not isinstance(env.action_space, gym.spaces.Box):
            raise RseInputError(
                f"{env_id}: bco here takes Box actions, not {type(env.action_space).__name__}"
            )
    elif not isinstance(env.action_space, AGENTS[kind][1]):
        raise RseInputError(
            f"{env_id}: {kind} cannot act in a {type(env.action_space).__name__} action space"
        )
    if agent_kwargs is not None and not isinstance(agent_kwargs, Mapping):
        raise RseInputError(
            f"agent_kwargs must be a mapping of keyword arguments, got {agent_kwargs!r}"
        )
    given_kwargs = dict(agent_kwargs or {})
    built_kwargs = check_agent_kwargs(kind, given_kwargs, model=model, net_arch=net_arch, make=make)
    if isinstance(demos, str) and demos.startswith(MINARI):
        demos = Demos.from_minari(demos[len(MINARI) :], flatten=flatten)
    if not isinstance(demos, Demos):
        demos = Demos.load(demos, state_shape=env.observation_space.shape)
    elif demos.state_shape != env.observation_space.shape:
        raise RseInputError(
            f"{demos.source}: states have shape {demos.state_shape}, {env_id}'s are "
            f"{env.observation_space.shape}"
        )
    n_held = max(1, round(held_out * demos.n_episodes)) if demos.n_episodes >= 2 else 0
    order = np.random.default_rng(seed).permutation(demos.n_episodes)
    heldout_idx, fit_idx = sorted(order[:n_held]), sorted(order[n_held:])
    fit_demos = Demos.from_trajectories([demos.states[i] for i in fit_idx], source=demos.source)
    heldout = Demos.from_trajectories(
        [demos.states[i] for i in (heldout_idx or fit_idx)], source=f"{demos.source} (held out)"
    )
    torch.set_num_threads(1)
    eval_seeds = evaluation_seeds(seed, eval_episodes)
    due = sorted({round(i * steps / (evaluations - 1)) for i in range(evaluations)})
    settings = {
        "env_id": env_id,
        "seed": seed,
        "demos": demos.source,
        "fit_episodes": fit_demos.n_episodes,
        "held_out_episodes": len(heldout_idx),
        "net_arch": net_arch if model != "bco" else list(BCO_HIDDEN),
        "agent_kwargs": given_kwargs,
        "eval_seeds": eval_seeds,
    }
    run = Run(
        make,
        env,
        kind,
        fit_demos,
        heldout,
        steps,
        seed,
        eval_seeds,
        due,
        tensorboard,
        built_kwargs,
        log,
    )
    if model in CONTROLS:
        result, save = train_control(run, model)
    elif model == "gaifo":
        result, save = train_gaifo(run)
    elif model == "bco":
        result, save = train_bco(run)
    else:
        result, save = train_paper_reward(
            run, model, psi, scale, model_file, shift, absorbing, scale_rule or DEFAULT_SCALE_RULE
        )
    result = {**settings, **result}
    with building(Path(results)) as tmp:
        save(tmp)
        write_json(tmp / "result.json", result)
        _figure(result, tmp / "curve.png")
        write_json(tmp / "provenance.json", provenance(time.time() - start))
    first, last = result["env_return"][0], result["env_return"][-1]
    log(f"wrote {results}: the env's return {first:.4g} → {last:.4g}")
    return result


def _results_json(results: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    folder = Path(results)
    path = folder / "result.json"
    if not path.is_file():
        raise RseInputError(f"{folder}: no result.json (not a results folder of rse imitate)")
    return folder, json.loads(path.read_text())


def load_reward(results: str | os.PathLike) -> tuple[EstimatedReward, Termination]:
    """The estimated reward an ``imitate`` run trained on, rebuilt from its results
    folder: its state model (``model.pt``), ψ, scale and episode-end treatment
    (``result.json``): ``(reward, termination)``, what :class:`EstimatedRewardWrapper`
    takes (``EstimatedRewardWrapper(env, reward, termination=termination)``).

    Raises:
        RseInputError: not a results folder, or one of a method without a state model
            (GAIfO, BCO, the controls).
    """
    folder, result = _results_json(results)
    if "psi" not in result or not (folder / MODEL_FILE).is_file():
        raise RseInputError(
            f"{folder}: the {result.get('model')!r} run has no estimated reward to load"
        )
    reward = EstimatedReward(
        load_state_model(folder / MODEL_FILE), psi=result["psi"], scale=result["scale"]
    )
    t = result["termination"]
    termination = Termination.of_psi(reward, t["absorbing"], t["shift"], t["gamma"])
    return reward, termination


def load_agent(results: str | os.PathLike):
    """The agent an ``imitate`` run trained, from its results folder: the
    stable-baselines3 algorithm (``agent.zip``, ``predict(obs, deterministic=True)``).

    Raises:
        RseInputError: not a results folder, or no saved stable-baselines3 agent (BCO;
            the batched learner keeps its actor's weights in ``actor.pt``).
    """
    import stable_baselines3

    folder, result = _results_json(results)
    path = folder / AGENT_FILE
    name = str(result.get("agent", "")).split()
    if not path.is_file() or len(name) < 2 or name[0] != "stable-baselines3":
        raise RseInputError(f"{folder}: no stable-baselines3 agent saved ({AGENT_FILE})")
    algo = name[1].rstrip(",")
    return getattr(stable_baselines3, algo).load(path, device="cpu")
