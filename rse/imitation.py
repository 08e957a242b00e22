"""From state-only demonstrations of your own task to a trained agent, in one call:
``rse.imitate(env_id, demos, ...)`` or ``python -m rse imitate ENV_ID --demos FILE``.

The steps are the paper's (Algorithm 1) on any gymnasium env with a ``Box``
observation: fit a state model to the demonstrations (or load one), check the estimated
reward on held-out demonstrations, a random policy and standing still before anything
trains on it, train a stable-baselines3 agent on the estimated reward alone, and
evaluate it on the env's own reward. Everything lands in one folder, written atomically
(:func:`rse.store.building`): ``result.json``, ``provenance.json``, ``model.pt`` and
``curve.png``.

**ψ's scale.** The experiments' configs keep the paper's constants. On a new task the
scale decides whether the reward is flat, so by default it is calibrated from the
demonstrations by one stated rule (:func:`calibrated_scale`): ψ's argument is 1 at the
median error of the model on held-out expert transitions.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rse.demos import Demos
from rse.errors import RseInputError
from rse.lfo import (
    DEFAULT_LFO,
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
    EstimatedReward,
    EstimatedRewardWrapper,
    Termination,
    VecEstimatedReward,
    check_absorbing,
)
from rse.stats import bootstrap_interval
from rse.store import building, provenance, write_json

#: the stable-baselines3 algorithms ``agent`` names, and the action spaces they take
AGENTS: dict[str, tuple[str, tuple[type, ...]]] = {
    "ddpg": ("DDPG", (gym.spaces.Box,)),
    "td3": ("TD3", (gym.spaces.Box,)),
    "sac": ("SAC", (gym.spaces.Box,)),
    "dqn": ("DQN", (gym.spaces.Discrete,)),
    "a2c": ("A2C", (gym.spaces.Box, gym.spaces.Discrete)),
    "ppo": ("PPO", (gym.spaces.Box, gym.spaces.Discrete)),
}
#: the agents that learn from a replay (GAIfO relabels it)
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
#: the prefix of ``demos`` that names a Minari dataset on this machine (``minari:ID``)
MINARI = "minari:"
#: ψ whose scale :func:`calibrated_scale` can set (the others have an offset to choose)
CALIBRATED = ("tanh", "gaussian")


def calibrated_scale(psi: str, heldout_errors: np.ndarray) -> float:
    """The scale that puts ψ's argument at 1 for the median held-out expert error:
    ``scale · median(‖e‖)^p = 1`` (``p`` = 2 for the Gaussian ψ, else 1). So a
    typical expert transition earns ``-tanh(1) ≈ -0.76`` (tanh) or ``exp(-1) ≈ 0.37``
    (Gaussian), and transitions far from the demonstrations earn about ``-1`` or 0.

    Args:
        psi: ``"tanh"`` or ``"gaussian"`` (:data:`CALIBRATED`).
        heldout_errors: ``(n,)``, the model's ``‖e‖`` on held-out expert transitions.
    """
    if psi not in CALIBRATED:
        raise RseInputError(f"psi {psi!r} has no calibration rule; give --scale")
    median = float(np.median(np.asarray(heldout_errors, dtype=np.float64)))
    if not math.isfinite(median) or median <= 0:
        raise RseInputError(
            f"the median held-out error is {median}: the model reproduces the held-out "
            "demonstrations exactly, so no scale can be calibrated; give --scale"
        )
    return 1.0 / median ** PSI[psi][1]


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
    left out where the zero action is not in the space), and ``expert_first``: whether
    the held-out expert earns more than each of the others by intervals that do not
    overlap."""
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
    return cells


def _make_agent(agent: str, venv, seed: int, tensorboard: str | None, **kwargs: Any):
    import stable_baselines3
    from stable_baselines3.common.noise import NormalActionNoise

    if agent in ("ddpg", "td3"):  # SB3 adds it to actions scaled to [-1, 1]
        n = int(np.prod(venv.action_space.shape))
        kwargs.setdefault("action_noise", NormalActionNoise(np.zeros(n), np.full(n, ACTION_NOISE)))
    cls = getattr(stable_baselines3, AGENTS[agent][0])
    return cls(
        "MlpPolicy",
        venv,
        seed=seed,
        verbose=0,
        device="cpu",
        gamma=GAMMA,
        tensorboard_log=tensorboard,
        **kwargs,
    )


def _returns(
    act: Callable[[np.ndarray], np.ndarray],
    env: gym.Env,
    seeds: list[int],
    score: Callable[[np.ndarray, np.ndarray], float] | None = None,
) -> tuple[float, float | None]:
    """Mean return of the policy ``act`` on the env's own reward and on the learned one:
    ``env`` is an :class:`EstimatedRewardWrapper` (its reward is the estimated one and
    ``info["env_reward"]`` the env's) or, with ``score`` (a transition's learned reward),
    the env itself; ``None`` where there is neither."""
    env_total, learned_total = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        done, r_env, r_learned = False, 0.0, 0.0
        while not done:
            nxt, reward, terminated, truncated, info = env.step(act(obs))
            r_env += float(info.get("env_reward", reward))
            r_learned += float(reward) if score is None else score(obs, nxt)
            obs, done = nxt, terminated or truncated
        env_total.append(r_env)
        learned_total.append(r_learned)
    learned = None if score is None and "env_reward" not in info else float(np.mean(learned_total))
    return float(np.mean(env_total)), learned


class _Evaluate:
    """The agent's evaluations at the due env steps (the first before training), and
    with ``tensorboard``, the env's and the estimated reward per step through
    stable-baselines3's logger (``reward/env``, ``reward/estimated``, ``eval/env_return``)."""

    def __init__(self, env, seeds, due, score=None) -> None:
        self.env, self.seeds, self.due, self.score = env, seeds, due, score
        self.rows: list[tuple[int, float, float | None]] = []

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
                if self.num_timesteps in outer.due[1:]:
                    outer._evaluate(self, self.num_timesteps)
                return True

        return Evaluate()

    def _evaluate(self, cb, steps: int) -> None:
        def act(obs: np.ndarray) -> np.ndarray:
            return cb.model.predict(obs, deterministic=True)[0]

        row = (steps, *_returns(act, self.env, self.seeds, self.score))
        self.rows.append(row)
        cb.logger.record("eval/env_return", row[1])
        cb.logger.dump(steps)  # each evaluation at its own step, not at the next log


class _TransitionScore:
    """A learned reward of transitions (GAIfO's discriminator) in the form
    :func:`reward_check` reads: ``(B, n, obs)`` windows and ``(B, obs)`` next states."""

    history_length = 1

    def __init__(self, discriminator) -> None:
        self.discriminator = discriminator

    def __call__(self, history: np.ndarray, action, next_state: np.ndarray) -> np.ndarray:
        return self.discriminator.predict(history[:, -1], next_state).astype(np.float64)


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


def imitate(
    env_id: str,
    demos: Demos | str | os.PathLike,
    *,
    results: str | os.PathLike,
    model: str = "ns",
    agent: str = "auto",
    steps: int = 20_000,
    seed: int = 0,
    psi: str = "tanh",
    scale: float | None = None,
    model_file: str | os.PathLike | None = None,
    evaluations: int = 10,
    eval_episodes: int = 5,
    held_out: float = 0.1,
    flatten: bool = False,
    shift: float = 0.0,
    absorbing: str | None = None,
    tensorboard: str | os.PathLike | None = None,
    net_arch: Sequence[int] | None = None,
    log=print,
) -> dict[str, Any]:
    """Fit (or load) a state model of ``demos``, check its reward, train an agent on it
    and evaluate it on ``env_id``'s own reward; the result is also written under
    ``results`` (see the module docstring). With ``model`` ``"gaifo"`` or ``"bco"``, the
    same on the same demonstrations with a method after the paper's (:mod:`rse.lfo`).

    Args:
        env_id: a registered gymnasium id with a ``Box`` observation (a ``Dict`` one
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
            Gaussian noise of :data:`ACTION_NOISE` of the action range); ``"auto"``: TD3
            for a ``Box`` action, DQN for a ``Discrete`` one.
        steps: the agent's env steps (BCO's exploration included).
        psi: ψ of the estimated reward (``rse.rewards.PSI``).
        scale: ψ's scale; ``None``: :func:`calibrated_scale`.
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

    Returns:
        The stored result: ``steps`` and ``env_return`` (the env's mean return at each
        evaluation), ``estimated_return`` (the learned reward's return on the same
        episodes; for GAIfO the discriminator's of that moment; ``None`` for BCO, which
        has no reward), ``scale`` and how it was set, the reward check, and the settings.
    """
    start = time.time()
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
        raise RseInputError(f"gaifo relabels an off-policy replay; {agent} has none")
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
    if model in MODELS:
        check_absorbing(psi, absorbing)
        if scale is None and psi not in CALIBRATED:
            raise RseInputError(f"psi {psi!r} has no calibration rule; give --scale")
    for name, value, low in (("steps", steps, 1), ("evaluations", evaluations, 2)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise RseInputError(f"{name} must be an integer ≥ {low}, got {value!r}")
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
    import rse  # noqa: F401  (registers the package's ids)

    if env_id not in gym.registry:
        raise RseInputError(f"unknown environment id {env_id!r}")

    def make() -> gym.Env:
        env = gym.make(env_id)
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
    eval_seeds = list(range(1_000 + seed, 1_000 + seed + eval_episodes))
    due = sorted({round(i * steps / (evaluations - 1)) for i in range(evaluations)})
    settings = {
        "env_id": env_id,
        "seed": seed,
        "demos": demos.source,
        "fit_episodes": fit_demos.n_episodes,
        "held_out_episodes": len(heldout_idx),
        "net_arch": net_arch if model != "bco" else list(BCO_HIDDEN),
    }
    agent_kwargs = {} if net_arch is None else {"policy_kwargs": {"net_arch": net_arch}}
    run = _Run(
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
        agent_kwargs,
        log,
    )
    if model in CONTROLS:
        result, save = _run_control(run, model)
    elif model == "gaifo":
        result, save = _run_gaifo(run)
    elif model == "bco":
        result, save = _run_bco(run)
    else:
        result, save = _run_paper_reward(run, model, psi, scale, model_file, shift, absorbing)
    result = {**settings, **result}
    with building(Path(results)) as tmp:
        save(tmp)
        write_json(tmp / "result.json", result)
        _figure(result, tmp / "curve.png")
        write_json(tmp / "provenance.json", provenance(time.time() - start))
    first, last = result["env_return"][0], result["env_return"][-1]
    log(f"wrote {results}: the env's return {first:.4g} → {last:.4g}")
    return result


def _check_line(check: dict[str, Any]) -> str:
    return (
        "reward check, per step: "
        + ", ".join(f"{k} {v['mean']:.3f}" for k, v in check.items() if isinstance(v, dict))
        + ("" if check["expert_first"] else " (the held-out expert is not first)")
    )


@dataclass(frozen=True)
class _Run:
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


def _run_paper_reward(
    run: _Run,
    model: str,
    psi: str,
    scale: float | None,
    model_file: str | os.PathLike | None,
    shift: float,
    absorbing: str | None,
) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """The paper's Algorithm 1: a state model, its reward checked, an agent trained on it."""
    if model_file is not None:
        state_model: StateModel = load_state_model(model_file)
        if state_model.uses_action:
            raise RseInputError(
                f"{model_file}: a {state_model.kind} model reads actions, which state-only "
                "demonstrations do not have"
            )
    else:
        epochs = STATE_MODELS[model][1]["epochs"]
        run.log(f"fitting {model} on {run.fit_demos.n_episodes} episodes ({epochs} epochs)")
        state_model = fit_state_model(model, run.fit_demos, seed=run.seed, progress=False)
    windows, nexts, _ = run.heldout.transitions(history=max(state_model.history_length, 1))
    errors = state_model.prediction_error(windows, None, nexts)
    rule = "given"
    if scale is None:
        scale, rule = calibrated_scale(psi, errors), "1 / median held-out error ** p"
    reward = EstimatedReward(state_model, psi=psi, scale=scale)
    termination = Termination.of_psi(reward, absorbing, shift, GAMMA)
    # checks the model against the env
    wrapped = EstimatedRewardWrapper(run.make(), reward, termination=termination)
    run.log(f"reward: ψ={psi}, scale {scale:.4g} ({rule}), rewards {PSI_RANGE[psi]}")
    check = reward_check(run.env, reward, run.heldout, len(run.eval_seeds), run.seed)
    run.log(_check_line(check))

    from stable_baselines3.common.env_util import make_vec_env

    venv = VecEstimatedReward(
        make_vec_env(run.make, n_envs=1, seed=run.seed), reward, termination=termination
    )
    learner = _make_agent(run.kind, venv, run.seed, run.tensorboard, **run.agent_kwargs)
    evaluate = _Evaluate(wrapped, run.eval_seeds, run.due)
    learner.learn(run.steps, callback=evaluate.callback(), tb_log_name=f"{model}-seed{run.seed}")
    venv.close()
    rows = evaluate.rows
    result = {
        "model": model if model_file is None else f"{state_model.kind} from {model_file}",
        "agent": f"stable-baselines3 {AGENTS[run.kind][0]}",
        "psi": psi,
        "scale": float(scale),
        "scale_rule": rule,
        "termination": {
            "shift": termination.shift,
            "absorbing": absorbing,
            "absorbing_reward": termination.absorbing,
            "gamma": termination.gamma,
        },
        "median_held_out_error": float(np.median(errors)),
        "steps": [r[0] for r in rows],
        "env_return": [r[1] for r in rows],
        "estimated_return": [r[2] for r in rows],
        "reward_check": check,
    }
    return result, lambda folder: state_model.save(folder / "model.pt")


def _state_pairs(demos: Demos) -> tuple[np.ndarray, np.ndarray]:
    """The demonstrations' transitions as ``(N, obs_dim)`` ``s`` and ``s′`` (states only)."""
    windows, nexts, _ = demos.transitions()
    return windows[:, -1].reshape(len(windows), -1), nexts.reshape(len(nexts), -1)


class _ZeroReward(gym.Wrapper):
    """Zero reward at every step; the env's in ``info["env_reward"]``."""

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, 0.0, terminated, truncated, {**info, "env_reward": reward}


def _run_control(run: _Run, which: str) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """The same agent at the same steps on the env's own reward (``"env"``: what the
    estimated reward stands in for) or on zero reward (``"zero"``: what the agent does
    with no reward at all)."""
    from stable_baselines3.common.env_util import make_vec_env

    wrap = _ZeroReward if which == "zero" else None
    venv = make_vec_env(run.make, n_envs=1, seed=run.seed, wrapper_class=wrap)
    learner = _make_agent(run.kind, venv, run.seed, run.tensorboard, **run.agent_kwargs)
    evaluate = _Evaluate(run.make(), run.eval_seeds, run.due)
    learner.learn(run.steps, callback=evaluate.callback(), tb_log_name=f"{which}-seed{run.seed}")
    venv.close()
    rows = evaluate.rows
    result = {
        "model": which,
        "agent": f"stable-baselines3 {AGENTS[run.kind][0]}",
        "reward": "the env's own" if which == "env" else "zero at every step",
        "steps": [r[0] for r in rows],
        "env_return": [r[1] for r in rows],
        "estimated_return": [None for _ in rows],
        "reward_check": None,
    }
    return result, lambda folder: None


def _run_gaifo(run: _Run) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """GAIfO (:mod:`rse.lfo`): the agent's replay relabelled by a discriminator trained
    beside it; its reward checked at the end as the paper's are before training."""
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env

    lfo = DEFAULT_LFO
    obs, nxt = _state_pairs(run.fit_demos)
    torch.manual_seed(run.seed)
    disc = TransitionDiscriminator(obs.shape[1], lfo.disc_hidden)
    trainer = DiscriminatorTrainer(disc, obs, nxt, lfo, run.seed)
    venv = make_vec_env(run.make, n_envs=1, seed=run.seed)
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

    evaluate = _Evaluate(run.make(), run.eval_seeds, run.due, score)
    callbacks = CallbackList([evaluate.callback(), gaifo])
    learner.learn(run.steps, callback=callbacks, tb_log_name=f"gaifo-seed{run.seed}")
    venv.close()
    check = reward_check(
        run.env, _TransitionScore(disc), run.heldout, len(run.eval_seeds), run.seed
    )
    run.log("GAIfO's discriminator at the end, " + _check_line(check))
    rows = evaluate.rows
    result = {
        "model": "gaifo",
        "agent": f"stable-baselines3 {AGENTS[run.kind][0]}, GAIfO (rse.lfo)",
        "reward": "the discriminator's logit log D - log(1 - D)",
        "steps": [r[0] for r in rows],
        "env_return": [r[1] for r in rows],
        "estimated_return": [r[2] for r in rows],
        "reward_check": check,
        "discriminator": gaifo.history,
    }
    return result, lambda folder: torch.save(disc.state_dict(), folder / "discriminator.pt")


def _run_bco(run: _Run) -> tuple[dict[str, Any], Callable[[Path], None]]:
    """BCO(α) (:func:`rse.lfo.run_bco`) on the env with its actions rescaled to [-1, 1]
    (the inverse dynamics model's and the cloned policy's tanh range)."""

    def make_scaled() -> gym.Env:
        return gym.wrappers.RescaleAction(run.make(), -1.0, 1.0)

    obs, nxt = _state_pairs(run.fit_demos)
    scaled = make_scaled()

    def evaluate(act: Callable[[np.ndarray], np.ndarray]) -> float:
        return _returns(act, scaled, run.eval_seeds)[0]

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
        "steps": [r[1] for r in rows],
        "env_return": [r[2] for r in rows],
        "estimated_return": [None for _ in rows],
        "reward_check": None,
        **extras,
    }
    return result, lambda folder: None
