"""A replay buffer for stacked frames that stores each frame once.

Flappy Bird's observation is a stack of the last ``S`` = 4 frames, ``(S, H, W)`` uint8,
and SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` keeps two full stacks
per transition: ``2·S·H·W`` bytes, 51 kB at 80×80, 102 GB at the paper's 2M transitions
(§6.4). Consecutive stacks share ``S − 1`` frames, so :class:`FrameReplayBuffer` keeps
every distinct frame once in a ring and each transition as ``2·S`` references into it:
about ``H·W`` bytes per transition (13 GiB at 2M) and the same samples, drawn with the
same random numbers, as SB3's buffer (tested).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

#: frames kept per transition beyond one: a new episode's first stack adds at least one
#: frame of its own (its ``S`` copies of the first frame are one frame), so 0.1 holds
#: episodes of 10 steps or more on average
FRAME_HEADROOM = 0.1


def is_frame_stack(space: spaces.Space) -> bool:
    """Whether observations are stacks of uint8 frames ``(S, H, W)`` (S ≥ 2)."""
    shape = getattr(space, "shape", None) or ()
    box = isinstance(space, spaces.Box) and space.dtype == np.uint8
    return box and len(shape) == 3 and shape[0] > 1


class FrameReplayBuffer(ReplayBuffer):
    """SB3's :class:`ReplayBuffer` (``optimize_memory_usage=False``, timeouts handled as
    its default) for observations ``(S, H, W)`` whose consecutive stacks shift by one
    frame. It samples exactly what SB3's buffer samples for the same transitions and the
    same ``np.random`` state.

    A stack is stored as ``S`` frame serial numbers: an observation that equals the
    previous transition's next observation (the episode goes on) reuses its references,
    a next observation that is the observation shifted by one adds one frame, and any
    other stack (a reset, a terminal observation) adds its distinct frames. The ring has
    ``ceil(buffer_size · (1 + frame_headroom)) + 2·S`` frames per env; a run that would
    overwrite a frame a stored transition still needs stops with an error.

    Args:
        frame_headroom: see :data:`FRAME_HEADROOM`.
        Others: as :class:`ReplayBuffer`.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: Any = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        frame_headroom: float = FRAME_HEADROOM,
    ) -> None:
        if not is_frame_stack(observation_space):
            raise ValueError(f"FrameReplayBuffer needs (S, H, W) uint8 stacks: {observation_space}")
        if optimize_memory_usage:
            raise ValueError("FrameReplayBuffer already stores each frame once")
        # SB3's fields, without its two (buffer_size, n_envs, S, H, W) arrays
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        shape = (self.buffer_size, self.n_envs)
        self.actions = np.zeros(
            (*shape, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype)
        )
        self.rewards = np.zeros(shape, dtype=np.float32)
        self.dones = np.zeros(shape, dtype=np.float32)
        self.timeouts = np.zeros(shape, dtype=np.float32)
        self.stack = int(self.obs_shape[0])
        self.ring = int(np.ceil(self.buffer_size * (1 + frame_headroom))) + 2 * self.stack
        self.frames = np.zeros((self.n_envs, self.ring, *self.obs_shape[1:]), np.uint8)
        self.written = np.zeros(self.n_envs, np.int64)  # frames written per env so far
        self.obs_refs = np.zeros((*shape, self.stack), np.int64)
        self.next_refs = np.zeros((*shape, self.stack), np.int64)
        self._last: list[np.ndarray | None] = [None] * self.n_envs  # each env's last next refs

    @staticmethod
    def bytes_needed(buffer_size: int, frame_shape: tuple[int, ...], stack: int) -> int:
        """The memory of a full buffer of one env (frames and references; the actions,
        rewards and flags are SB3's)."""
        ring = int(np.ceil(buffer_size * (1 + FRAME_HEADROOM))) + 2 * stack
        return ring * int(np.prod(frame_shape)) + buffer_size * (2 * stack * 8 + 16)

    # -- storage ------------------------------------------------------------------
    def _oldest_needed(self, env: int) -> int:
        """The oldest frame serial a stored transition of ``env`` still needs, the row
        being overwritten now excluded (each row needs frames no older than its
        predecessor's)."""
        if self.full:
            row = (self.pos + 1) % self.buffer_size
        elif self.pos > 0:
            row = 0
        else:
            return int(self.written[env])
        return int(min(self.obs_refs[row, env].min(), self.next_refs[row, env].min()))

    def _write(self, env: int, frame: np.ndarray, oldest: int) -> int:
        serial = int(self.written[env])
        if serial - self.ring >= oldest:
            raise RuntimeError(
                f"FrameReplayBuffer: more than {self.ring} frames for {self.buffer_size} "
                "transitions (episodes shorter than the headroom allows); raise frame_headroom"
            )
        self.frames[env, serial % self.ring] = frame
        self.written[env] += 1
        return serial

    def _store_stack(self, env: int, stack: np.ndarray, oldest: int) -> np.ndarray:
        refs = np.empty(self.stack, np.int64)
        for i, frame in enumerate(stack):
            if i and np.array_equal(frame, stack[i - 1]):
                refs[i] = refs[i - 1]
            else:
                refs[i] = self._write(env, frame, oldest)
        return refs

    def _stack_of(self, env: int, refs: np.ndarray) -> np.ndarray:
        return self.frames[env, refs % self.ring]

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """As :meth:`ReplayBuffer.add`: ``obs``/``next_obs`` ``(n_envs, S, H, W)``."""
        obs = np.asarray(obs).reshape(self.n_envs, *self.obs_shape)
        next_obs = np.asarray(next_obs).reshape(self.n_envs, *self.obs_shape)
        for e in range(self.n_envs):
            oldest = self._oldest_needed(e)
            last = self._last[e]
            if last is not None and np.array_equal(self._stack_of(e, last), obs[e]):
                o = last
            else:
                o = self._store_stack(e, obs[e], oldest)
            if np.array_equal(next_obs[e, :-1], obs[e, 1:]):
                if np.array_equal(next_obs[e, -1], obs[e, -1]):
                    new = o[-1]
                else:
                    new = self._write(e, next_obs[e, -1], oldest)
                n = np.append(o[1:], new)
            else:
                n = self._store_stack(e, next_obs[e], oldest)
            self.obs_refs[self.pos, e], self.next_refs[self.pos, e] = o, n
            self._last[e] = n
        self.actions[self.pos] = np.array(action).reshape((self.n_envs, self.action_dim))
        self.rewards[self.pos] = np.array(reward)
        self.dones[self.pos] = np.array(done)
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = np.array(
                [info.get("TimeLimit.truncated", False) for info in infos]
            )
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002 - SB3's draw

        def stacks(refs: np.ndarray) -> np.ndarray:
            r = refs[batch_inds, env_indices] % self.ring  # (B, S)
            return self.frames[env_indices[:, None], r]

        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        data = (
            self._normalize_obs(stacks(self.obs_refs), env),
            self.actions[batch_inds, env_indices, :],
            self._normalize_obs(stacks(self.next_refs), env),
            dones.reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))
