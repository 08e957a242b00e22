"""The methods :func:`rse.imitate` runs on a user's env, one function each: the paper's
Algorithm 1 (a state model's estimated reward, checked before an agent trains on it:
:func:`train_paper_reward`), the later state-only methods (:func:`train_gaifo`,
:func:`train_bco`; :mod:`rse.lfo`) and the controls at equal steps
(:func:`train_control`). What they share lives in modules of its own, whose names are
also importable from here: the agents (:mod:`rse.agents`: :data:`AGENTS`,
:class:`rse.agents.NamedAgent`, :func:`rse.agents.make_agent`), ``--agent-kwargs``
(:mod:`rse.agent_kwargs`), ψ's calibrated scale and the reward check
(:mod:`rse.imitate_reward`, judged by :mod:`rse.reward_check_rule`) and the evaluations
(:mod:`rse.imitate_evaluation`)."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rse.agent_kwargs import (
    BATCHED_KWARGS,
    GAIFO_SETS,
    RSE_SETS,
    check_agent_kwargs,
    parse_agent_kwargs,
)
from rse.agents import (
    ACTION_NOISE,
    AGENTS,
    BATCHED,
    GAMMA,
    OFF_POLICY,
    NamedAgent,
    batched_ddpg_settings,
    make_agent,
)
from rse.atomic_write import save_torch
from rse.demos import Demos
from rse.errors import RseInputError
from rse.imitate_evaluation import (
    EVAL_SEED,
    DueEvaluations,
    Evaluation,
    curve,
    evaluation_seeds,
    policy_returns,
)
from rse.imitate_reward import (
    CALIBRATED,
    DEFAULT_SCALE_RULE,
    FLAT,
    SCALE_RULES,
    TransitionScore,
    calibrated_scale,
    check_line,
    flat_away,
    random_policy_errors,
    reward_check,
)
from rse.lfo import DEFAULT_LFO, gaifo_parts, run_bco
from rse.models import STATE_MODELS, StateModel, fit_state_model, load_state_model
from rse.reward_check_rule import CHECKED, check_failures
from rse.rewards import (
    PSI_RANGE,
    EstimatedReward,
    EstimatedRewardWrapper,
    Termination,
    VecEstimatedReward,
)
from rse.store_layout import ACTOR_FILE, MODEL_FILE

__all__ = [
    # the methods and what they read
    "Run",
    "train_paper_reward",
    "train_control",
    "train_gaifo",
    "train_bco",
    "MODELS",
    "LFO_MODELS",
    "CONTROLS",
    "BCO_HIDDEN",
    "AGENT_FILE",
    # re-exported from their modules
    "ACTION_NOISE",
    "AGENTS",
    "BATCHED",
    "GAMMA",
    "OFF_POLICY",
    "batched_ddpg_settings",
    "BATCHED_KWARGS",
    "GAIFO_SETS",
    "RSE_SETS",
    "check_agent_kwargs",
    "parse_agent_kwargs",
    "EVAL_SEED",
    "Evaluation",
    "evaluation_seeds",
    "CALIBRATED",
    "DEFAULT_SCALE_RULE",
    "FLAT",
    "SCALE_RULES",
    "calibrated_scale",
    "flat_away",
    "reward_check",
    "CHECKED",
    "check_failures",
]
# imitate's line of a reward check, under the name the tests read it by
_check_line = check_line

#: the state models that learn from states alone (``fm`` and the GM with actions need
#: the demonstrations' actions; the frame models need stacked frames)
MODELS = ("gm", "ns", "lstm")
#: the later methods on the same state-only demonstrations (:mod:`rse.lfo`)
LFO_MODELS = ("gaifo", "bco")
#: the controls at equal steps: the agent on the env's own reward, and on zero reward
CONTROLS = ("env", "zero")
#: BCO's hidden layers (its inverse dynamics model's and its policy's)
BCO_HIDDEN = (256, 256)
#: the trained agent in a results folder: stable-baselines3's ``.zip``
#: (:func:`rse.load_agent`), or the batched learner's actor (``ACTOR_FILE``)
AGENT_FILE = "agent.zip"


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


def _agent_name(kind: str) -> str:
    if kind == BATCHED:
        return "rse.batched.BatchedDDPG (stable-baselines3 DDPG's defaults)"
    return f"stable-baselines3 {AGENTS[kind][0]}"


def _named(run: Run) -> NamedAgent:
    """The stable-baselines3 agent ``run`` trains (:func:`rse.agents.make_agent` builds it)."""
    return NamedAgent(run.kind, run.agent_kwargs, run.tensorboard)


def _learn(
    run: Run,
    evaluate: DueEvaluations,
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
        learner = make_agent(venv, _named(run), run.seed)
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
        on = (
            errors
            if scale_rule == "expert"
            else random_policy_errors(run.env, state_model, run.seed, len(run.eval_seeds))
        )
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
    run.log(check_line(check, reward.psi, reward.offset))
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

    evaluate = DueEvaluations(wrapped, run.eval_seeds, run.due, log=run.log)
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
        **curve(evaluate.rows),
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
    evaluate = DueEvaluations(run.make(), run.eval_seeds, run.due, log=run.log)
    zero = _ZeroReward if which == "zero" else None
    save_agent = _learn(run, evaluate, f"{which}-seed{run.seed}", wrapper=zero)
    result = {
        "model": which,
        "agent": _agent_name(run.kind),
        "reward": "the env's own" if which == "env" else "zero at every step",
        **curve(evaluate.rows),  # estimated_return: None (there is no learned reward)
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
    """GAIfO (:mod:`rse.lfo`, wired as the experiments' runs are: :func:`rse.lfo.gaifo_parts`):
    the agent's replay relabelled by a discriminator trained beside it; its reward
    checked at the end as the paper's are before training."""
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env

    obs, nxt = _state_pairs(run.fit_demos)
    venv = make_vec_env(run.make, n_envs=1, seed=run.seed, wrapper_class=_WarnAtTermination)
    gaifo = gaifo_parts(venv, _named(run), obs, nxt, DEFAULT_LFO, run.seed)
    disc, learner = gaifo.discriminator, gaifo.agent

    def score(o: np.ndarray, n: np.ndarray) -> float:
        return float(disc.predict(np.asarray(o)[None], np.asarray(n)[None])[0])

    evaluate = DueEvaluations(run.make(), run.eval_seeds, run.due, score, log=run.log)
    callbacks = CallbackList([evaluate.callback(), gaifo.callback])
    learner.learn(run.steps, callback=callbacks, tb_log_name=f"gaifo-seed{run.seed}")
    evaluate.final(learner)
    venv.close()
    check = reward_check(run.env, TransitionScore(disc), run.heldout, len(run.eval_seeds), run.seed)
    run.log("GAIfO's discriminator at the end, " + check_line(check))
    result = {
        "model": "gaifo",
        "agent": f"stable-baselines3 {AGENTS[run.kind][0]}, GAIfO (rse.lfo)",
        "reward": "the discriminator's logit log D - log(1 - D)",
        **curve(evaluate.rows),
        "reward_check": check,
        "discriminator": gaifo.callback.history,
    }

    def save(folder: Path) -> None:
        gaifo.save(folder)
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
        evaluations.append(policy_returns(act, scaled, run.eval_seeds))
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
        **curve([(r[1], e) for r, e in zip(rows, evaluations, strict=True)]),
        "reward_check": None,
        **extras,
    }
    return result, lambda folder: None
