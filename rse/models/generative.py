"""The generative model (GM) of paper §3.2.1: a fully connected autoencoder of states."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rse.models.base import StateModel, mlp


class GenerativeModel(StateModel):
    """Autoencoder ``g`` with hidden layers 400-300-400 and ReLU (§4.1.1).

    Reconstructs ``s_{t+1}`` (eq. 3, 8-10), or ``[s_{t+1}, a_t]`` when ``use_action``
    (eq. 11). Its reward reads no history.
    """

    kind = "gm"
    history_length = 0

    def __init__(self, state_dim: int, hyper: dict[str, Any]) -> None:
        self.uses_action = bool(hyper.get("use_action", False))
        dim = state_dim + (int(hyper["action_dim"]) if self.uses_action else 0)
        super().__init__(state_dim, dim, dim, hyper)
        self.net = mlp([dim, *hyper["hidden"], dim])

    def network(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)

    def inputs_and_targets(
        self, history: np.ndarray, action: np.ndarray | None, next_state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(next_state, dtype=np.float32).reshape(len(next_state), -1)
        if self.uses_action:
            if action is None:
                raise ValueError("the GM with action (eq. 11) needs the action a_t")
            x = np.concatenate([x, np.asarray(action, dtype=np.float32).reshape(len(x), -1)], 1)
        return x, x
