"""The estimated rewards of the paper (eq. 3, 5, 8-28: ψ of a state model's error) and
the wrappers that put one in place of the environment's. The hand-designed rewards live
with their environments (eq. 6-7 in ``rse.envs.reacher``, eq. 18 in ``rse.envs.mover``,
eq. 21 in ``rse.envs.flappy``, eq. 23-25 in ``rse.envs.mario``)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from rse.errors import RseInputError
from rse.models.base import StateModel


def normalized_score(value: np.ndarray, worst: float, best: float) -> np.ndarray:
    """Fig. 2's normalization: ``worst`` ↦ 0, ``best`` ↦ 1 (linear, not clipped)."""
    return (np.asarray(value, dtype=np.float64) - worst) / (best - worst)


# -- estimated rewards (eq. 3, 5, 8-11) -------------------------------------------------

#: ψ of eq. 3/5 and the power of the error it reads: ``r = ψ(offset − scale·‖e‖^power)``
#: with ``e = s_{t+1} − prediction`` (offset 0 except in eq. 27-28).
PSI: dict[str, tuple[Callable[[np.ndarray], np.ndarray], int]] = {
    "tanh": (np.tanh, 1),  # eq. 8-17: tanh(−β‖e‖) = −tanh(β‖e‖)
    # eq. 19, 20, 22, a Gaussian of the error: exp(−‖e‖² / 2σ²), scale = 1 / (2σ²). The
    # paper prints ‖e‖₂ without the square; at its σ (0.002-0.02) that form is 0 for any
    # error above a few thousandths, so we read it as the usual squared distance.
    "gaussian": (np.exp, 2),
    "gaussian_unsquared": (np.exp, 1),  # eq. 19 exactly as printed: exp(−‖e‖ / 2σ²)
    "linear": (lambda x: x, 1),  # eq. 27 with offset 1: 1 − ‖e‖
    "relu": (lambda x: np.maximum(x, 0.0), 1),  # eq. 28 with offset ζ: max(0, ζ − ‖e‖)
}


class EstimatedReward:
    """``r_t = ψ(offset − scale · ‖target − prediction‖₂^p)`` for a fitted
    :class:`StateModel` (``p`` = 2 for the Gaussian ψ, else 1; see :data:`PSI`).

    For a GM the target is ``s_{t+1}`` (or ``[s_{t+1}, a_t]``) and the prediction its
    reconstruction (eq. 3, 8-11); for a predictor the target is ``s_{t+1}`` and the
    prediction ``h(s_t)`` (eq. 5).

    Args:
        model: the state model.
        psi: a key of :data:`PSI`.
        scale: β (or γ, or 1/(2σ²)) of the paper's equation.
        offset: 1 of eq. 27, ζ of eq. 28; 0 elsewhere.
    """

    def __init__(
        self, model: StateModel, psi: str = "tanh", scale: float = 1.0, offset: float = 0.0
    ) -> None:
        if not isinstance(psi, str) or psi not in PSI:
            raise RseInputError(f"unknown psi {psi!r}; known: {', '.join(PSI)}")
        for what, value in (("scale", scale), ("offset", offset)):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise RseInputError(f"{what} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise RseInputError(f"{what} must be finite, got {value!r}")
        self.model, self.psi, self.scale, self.offset = model, psi, float(scale), float(offset)

    @property
    def history_length(self) -> int:
        return self.model.history_length

    def check_spaces(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        """That the env's observations (and actions, for a model that reads ``a_t``) are
        the size the model was fitted on: a reward built for another env fails here, at
        wrapping, not at the first step."""
        shape = getattr(observation_space, "shape", None)
        size = int(np.prod(shape)) if shape else None
        if size != self.model.state_dim:
            raise RseInputError(
                f"the {self.model.kind} model was fitted on states of size "
                f"{self.model.state_dim}; this env's observations have shape {shape}"
            )
        if self.model.uses_action:
            act = getattr(action_space, "shape", None)
            if int(np.prod(act or (1,))) != int(self.model.hyper["action_dim"]):
                raise RseInputError(
                    f"the {self.model.kind} model reads actions of size "
                    f"{self.model.hyper['action_dim']}; this env's actions have shape {act}"
                )

    def __call__(
        self, history: np.ndarray, action: np.ndarray | None, next_state: np.ndarray
    ) -> np.ndarray:
        """Batched reward.

        Args:
            history: ``(B, n, *state_shape)`` states up to ``s_t`` (``n`` ≥ the model's
                :attr:`history_length`; ignored by a GM).
            action: ``(B, act_dim)``, ``a_t``.
            next_state: ``(B, *state_shape)``, ``s_{t+1}``.

        Returns:
            ``(B,)`` float64 rewards.
        """
        return self.of_error(self.model.prediction_error(history, action, next_state))

    def of_error(self, error: np.ndarray) -> np.ndarray:
        """The reward of model errors ``‖target − prediction‖₂`` ``(B,)``: the formula
        alone, for rewards that share one model call (``rse.batched.AgentRewards``)."""
        psi, power = PSI[self.psi]
        return psi(self.offset - self.scale * np.asarray(error, np.float64) ** power)


# -- wrappers -------------------------------------------------------------------------


#: what each ψ pays, as the warning at an episode's termination says it
PSI_RANGE: dict[str, str] = {
    "tanh": "in (-1, 0]: an agent gains by ending episodes early where the env terminates",
    "gaussian": "in (0, 1]: every step alive is paid, a bonus for surviving",
    "gaussian_unsquared": "in (0, 1]: every step alive is paid, a bonus for surviving",
    "linear": "1 - scale·‖e‖, positive near the demonstrations: a bonus for surviving there",
    "relu": "in [0, offset]: a bonus for surviving near the demonstrations",
}


#: the least each ψ pays, its infimum over all errors (``None``: unbounded below); the
#: most is ψ at zero error, ``ψ(offset)`` (:meth:`Termination.of_psi`)
PSI_WORST: dict[str, float | None] = {
    "tanh": -1.0,
    "gaussian": 0.0,
    "gaussian_unsquared": 0.0,
    "linear": None,
    "relu": 0.0,
}


def check_absorbing(psi: str, absorbing: str | None) -> None:
    """That ``absorbing`` is ``None``, ``"worst"`` or ``"best"``, and that ψ has that
    value (the linear ψ of eq. 27 has no worst): one line, before anything is fitted."""
    if absorbing is None:
        return
    if absorbing not in ("worst", "best"):
        raise RseInputError(f"absorbing must be 'worst' or 'best', got {absorbing!r}")
    if absorbing == "worst" and PSI_WORST[psi] is None:
        raise RseInputError(f"ψ={psi} is unbounded below: it has no worst value to absorb at")


@dataclass(frozen=True)
class Termination:
    """What an episode that the env *terminates* (not a time limit) pays, for rewards
    whose sign would otherwise make ending episodes pay (ψ = tanh, in (−1, 0]) or
    prolonging them (the Gaussian ψ, in (0, 1]).

    - ``shift``: a constant added to every step's estimated reward (tanh with shift 1
      pays in (0, 1], a bonus for surviving; the Gaussian with shift −1 in (−1, 0]).
    - ``absorbing``: the reward ``r_abs`` of an absorbing state entered at termination
      and never left (Kostrikov et al. 2019, *Discriminator-Actor-Critic*, §4.2), paid at
      the terminal step as its discounted return ``γ·r_abs / (1 − γ)``. The agent's
      update does not bootstrap past a termination, so that is exactly the value of
      staying there. ψ's worst value (an expert that never terminates: a fall) makes
      ending worse than any step; its best (an expert whose episodes end at a goal)
      makes reaching the end as good as the demonstrations (:meth:`of_psi`). For
      ψ = tanh at offset 0 the best is 0, what a termination pays untreated.
    - ``gamma``: the agent's discount.
    """

    shift: float = 0.0
    absorbing: float | None = None
    gamma: float = 0.99

    def __post_init__(self) -> None:
        for what, value in (("shift", self.shift), ("absorbing", self.absorbing)):
            if value is not None and not math.isfinite(value):
                raise RseInputError(f"{what} must be a finite number, got {value!r}")
        if not 0 <= self.gamma < 1:
            raise RseInputError(f"gamma must be in [0, 1), got {self.gamma}")

    @classmethod
    def of_psi(
        cls, reward: EstimatedReward, absorbing: str | None, shift: float = 0.0, gamma: float = 0.99
    ) -> Termination:
        """``absorbing`` ``"worst"`` (ψ's infimum, :data:`PSI_WORST`) or ``"best"`` (ψ at
        zero error, ``ψ(offset)``), plus ``shift``; ``None``: no absorbing state."""
        check_absorbing(reward.psi, absorbing)
        if absorbing is None:
            return cls(shift=float(shift), gamma=gamma)
        if absorbing == "worst":
            value = float(PSI_WORST[reward.psi])
        else:
            value = float(PSI[reward.psi][0](np.float64(reward.offset)))
        return cls(shift=float(shift), absorbing=value + float(shift), gamma=gamma)

    @property
    def treated(self) -> bool:
        """Whether termination is treated at all (else the wrappers warn at the first)."""
        return self.shift != 0 or self.absorbing is not None

    @property
    def at_termination(self) -> float:
        """What the terminal step pays on top of its reward: ``γ·r_abs / (1 − γ)``, or 0."""
        if self.absorbing is None:
            return 0.0
        return self.gamma * self.absorbing / (1 - self.gamma)


def _warn_termination(reward: EstimatedReward) -> None:
    """Said once per wrapper, at the first episode the env terminates (not truncates):
    what the estimated reward's sign does to an agent that can end its episodes."""
    warnings.warn(
        f"the env terminated an episode: the estimated reward (ψ={reward.psi}) is "
        f"{PSI_RANGE[reward.psi]}. Check that the agent is not rewarded for ending or "
        "prolonging episodes (rse.rewards.Termination: an absorbing state, or a constant "
        "shift of the reward).",
        stacklevel=3,
    )


class HistoryWindows:
    """Per-env windows of the last ``n`` states, padded at episode start with ``s_0``."""

    def __init__(self, n: int) -> None:
        self.n = max(n, 1)
        self.buf: np.ndarray | None = None

    def reset(self, obs: np.ndarray, which: np.ndarray | None = None) -> None:
        obs = np.asarray(obs, dtype=np.float32)
        if self.buf is None or which is None:
            self.buf = np.repeat(obs[:, None], self.n, axis=1)
        else:
            self.buf[which] = np.repeat(obs[which][:, None], self.n, axis=1)

    def push(self, obs: np.ndarray) -> None:
        self.buf = np.concatenate([self.buf[:, 1:], np.asarray(obs, np.float32)[:, None]], 1)


class EstimatedRewardWrapper(gym.Wrapper):
    """Replace a gymnasium env's reward with an :class:`EstimatedReward`.

    The env's own reward moves to ``info["env_reward"]`` and the estimated one to
    ``info["estimated_reward"]``. If ``env_term`` names an ``info`` key (``"action_cost"``
    for the r_env of eq. 9-11), that value is added to the estimated reward. If
    ``target_key`` names an ``info`` key, the model's prediction is compared with that
    value of the new step (the bird's position of eq. 22) instead of the observation.
    ``termination`` (:class:`Termination`) shifts the reward and pays an absorbing state
    at a termination; without it the first termination warns what ψ's sign pays
    (``warn``, called with the reward: by default a warning naming
    :class:`Termination`; ``rse imitate`` passes one shared by its wrappers, said once).
    """

    def __init__(
        self,
        env: gym.Env,
        reward: EstimatedReward,
        env_term: str | None = None,
        target_key: str | None = None,
        termination: Termination | None = None,
        warn: Callable[[EstimatedReward], None] | None = None,
    ):
        super().__init__(env)
        reward.check_spaces(env.observation_space, env.action_space)
        self.reward_fn, self.env_term, self.target_key = reward, env_term, target_key
        self.termination = termination or Termination()
        self._history = HistoryWindows(reward.history_length)
        self._warned = self.termination.treated
        self._warn = warn or _warn_termination

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._history.reset(obs[None])
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        target = obs if self.target_key is None else info[self.target_key]
        estimated = float(
            self.reward_fn(self._history.buf, np.asarray(action)[None], np.asarray(target)[None])[0]
        )
        info = {**info, "env_reward": env_reward, "estimated_reward": estimated}
        reward = estimated + (float(info[self.env_term]) if self.env_term else 0.0)
        reward += self.termination.shift
        if terminated:
            reward += self.termination.at_termination
        self._history.push(obs[None])
        if terminated and not self._warned:
            self._warned = True
            self._warn(self.reward_fn)
        return obs, reward, terminated, truncated, info


class ConstantReward(gym.Wrapper):
    """A control for an estimated reward whose ψ pays every step (the Gaussian ψ of eq.
    19-22 lies in (0, 1]): every step pays ``value`` instead of the env's reward, which
    moves to ``info["env_reward"]``. With ``value`` the estimated reward's mean per step
    on the held-out expert (the reward check), what an agent learns from it alone is to
    prolong (or end) its episodes: the part of the estimated reward's result that its
    shape does not explain."""

    def __init__(self, env: gym.Env, value: float):
        super().__init__(env)
        if not math.isfinite(value):
            raise RseInputError(f"a constant reward must be a finite number, got {value!r}")
        self.value = float(value)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        return obs, self.value, terminated, truncated, {**info, "env_reward": env_reward}


class VecEstimatedReward(VecEnvWrapper):
    """The VecEnv form of :class:`EstimatedRewardWrapper`: one batched model call per
    step for all envs. Uses ``infos[i]["terminal_observation"]`` as ``s_{t+1}`` of an
    episode's last step, and restarts that env's history at the reset observation;
    ``env_term``, ``target_key``, ``termination`` and ``warn`` as there."""

    def __init__(
        self,
        venv: VecEnv,
        reward: EstimatedReward,
        env_term: str | None = None,
        target_key: str | None = None,
        termination: Termination | None = None,
        warn: Callable[[EstimatedReward], None] | None = None,
    ):
        super().__init__(venv)
        reward.check_spaces(venv.observation_space, venv.action_space)
        self.reward_fn, self.env_term, self.target_key = reward, env_term, target_key
        self.termination = termination or Termination()
        self._history = HistoryWindows(reward.history_length)
        self._actions: np.ndarray | None = None
        self._warned = self.termination.treated
        self._warn = warn or _warn_termination

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self._history.reset(obs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, env_rewards, dones, infos = self.venv.step_wait()
        next_state = np.array(obs, dtype=np.float32, copy=True)
        for i, done in enumerate(dones):
            if done:
                next_state[i] = infos[i]["terminal_observation"]
        target = next_state
        if self.target_key is not None:  # an episode's last info is that of its last step
            target = np.stack([np.asarray(info[self.target_key]) for info in infos])
        estimated = self.reward_fn(self._history.buf, self._actions, target)
        rewards = estimated + self.termination.shift
        for i, info in enumerate(infos):
            info["env_reward"] = float(env_rewards[i])
            info["estimated_reward"] = float(estimated[i])
            if self.env_term:
                rewards[i] += float(info[self.env_term])
            if dones[i] and not info.get("TimeLimit.truncated", False):
                rewards[i] += self.termination.at_termination
        self._history.push(next_state)
        if np.any(dones):
            self._history.reset(obs, which=np.asarray(dones, dtype=bool))
            terminated = any(
                d and not info.get("TimeLimit.truncated", False) for d, info in zip(dones, infos)
            )
            if terminated and not self._warned:
                self._warned = True
                self._warn(self.reward_fn)
        return obs, rewards.astype(np.float32), dones, infos
