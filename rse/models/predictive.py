"""Temporal sequence prediction models of paper §3.2.2: next state from the current state
(NS), from a finite history (LSTM), or from the state and the action (FM).

Each predicts ``s_{t+1}`` outright, as the paper's (``residual=False``, the default), or
as ``s_t`` plus a learned change (``residual=True``, our ablation: the same function, but
an under-trained network then falls back to "no change", which is what standing still
produces; see ``StateModel.residual``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from rse.errors import RseInputError
from rse.models.base import StateModel, mlp


def _last_states(history: np.ndarray, n: int, kind: str) -> np.ndarray:
    history = np.asarray(history, dtype=np.float32)
    if history.ndim < 3 or history.shape[1] < n:
        got = history.shape[1] if history.ndim >= 3 else "no"
        raise ValueError(
            f"the {kind} model needs a history of {n} state(s) per transition, "
            f"shaped (B, n, *state_shape); got {got} (shape {history.shape})"
        )
    return history[:, -n:]


class NextStateModel(StateModel):
    """NS: ``h(s_t) → s_{t+1}``, hidden layers as the GM (400-300-400, §4.1.2)."""

    kind = "ns"
    history_length = 1

    def anchor(self, x: torch.Tensor) -> torch.Tensor:
        return x

    def __init__(self, state_dim: int, hyper: dict[str, Any]) -> None:
        super().__init__(state_dim, state_dim, state_dim, hyper)
        self.net = mlp([state_dim, *hyper["hidden"], state_dim])

    def network(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)

    def inputs_and_targets(self, history, action, next_state):
        x = _last_states(history, 1, self.kind)[:, 0]
        return x, np.asarray(next_state, dtype=np.float32)


class ForwardModel(StateModel):
    """FM: ``f(s_t, a_t) → s_{t+1}``, hidden layers as the GM (§4.1.2, eq. 17)."""

    kind = "fm"
    history_length = 1
    uses_action = True

    def anchor(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, : self.state_dim]

    def __init__(self, state_dim: int, hyper: dict[str, Any]) -> None:
        dim = state_dim + int(hyper["action_dim"])
        super().__init__(state_dim, dim, state_dim, hyper)
        self.net = mlp([dim, *hyper["hidden"], state_dim])

    def network(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)

    def inputs_and_targets(self, history, action, next_state):
        if action is None:
            raise ValueError("the forward model (eq. 17) needs the action a_t")
        s = _last_states(history, 1, self.kind)[:, 0]
        x = np.concatenate([s, np.asarray(action, dtype=np.float32).reshape(len(s), -1)], 1)
        return x, np.asarray(next_state, dtype=np.float32)


#: where an LSTM's dropout acts during training (``hyper["dropout_at"]``):
#: ``"between"`` the outputs of each LSTM layer but the last (``nn.LSTM``'s ``dropout``);
#: ``"inputs"`` the inputs of every LSTM layer, the states themselves included, a mask
#: per time step (Chainer's ``NStepLSTM``; Keras's ``LSTM(dropout=…)`` drops the inputs
#: too, with one mask for all time steps). Both are off in eval mode, where the network
#: is the same either way.
DROPOUT_AT = ("between", "inputs")

_LSTM_WEIGHTS = ("weight_ih", "weight_hh", "bias_ih", "bias_hh")


class LSTMModel(StateModel):
    """LSTM: ``h(s_{t-n+1..t}) → s_{t+1}``, or ``h'`` → a selected part ``s'_{t+1}``.

    §4.1.2: two LSTM layers of 128 units with 30% dropout and tanh, then a 40-unit ReLU
    layer. Where the dropout acts is not in the paper: ``dropout_at`` (absent:
    ``"between"`` the layers, ``nn.LSTM``'s; ``"inputs"``: every layer's inputs, as Chainer's
    ``NStepLSTM`` and Keras's ``LSTM(dropout=…)``; :data:`DROPOUT_AT`).
    §4.2 uses two layers of 256 units; ``units``/``dense`` set the sizes and ``dense=0``
    drops the extra layer. The LSTM's cell nonlinearity is tanh (PyTorch's).
    ``target`` (a list of state indices, or ``None`` for all) selects the predicted part
    of the next state (eq. 20, 22).
    """

    kind = "lstm"

    def __init__(self, state_dim: int, hyper: dict[str, Any]) -> None:
        self.target = None if hyper.get("target") is None else [int(i) for i in hyper["target"]]
        out_dim = state_dim if self.target is None else len(self.target)
        if self.target is not None and not all(0 <= i < state_dim for i in self.target):
            raise ValueError(f"target indices {self.target} out of range for {state_dim} dims")
        super().__init__(state_dim, state_dim, out_dim, hyper)
        self.history_length = int(hyper["history"])
        units, layers = int(hyper["units"]), int(hyper["layers"])
        # dropout "between" the LSTM layers is nn.LSTM's own; on the layers' "inputs"
        # it is applied layer by layer in training (_inputs_dropout)
        self.dropout_at = hyper.get("dropout_at", "between")
        if self.dropout_at not in DROPOUT_AT:
            raise RseInputError(
                f"dropout_at must be one of {', '.join(DROPOUT_AT)}, got {self.dropout_at!r}"
            )
        between = float(hyper["dropout"]) if self.dropout_at == "between" else 0.0
        self.lstm = nn.LSTM(state_dim, units, num_layers=layers, dropout=between, batch_first=True)
        dense = int(hyper["dense"])
        head: list[nn.Module] = []
        if dense:
            head += [nn.Linear(units, dense), nn.ReLU()]
        head.append(nn.Linear(dense or units, out_dim))
        self.head = nn.Sequential(*head)

    @property
    def input_shape(self) -> tuple[int, ...]:
        return (self.history_length, self.state_dim)

    def anchor(self, x: torch.Tensor) -> torch.Tensor:
        last = x[:, -1]
        return last if self.target is None else last[:, self.target]

    def network(self, z: torch.Tensor) -> torch.Tensor:
        p = float(self.hyper["dropout"])
        if self.training and p and self.dropout_at == "inputs":
            out = self._inputs_dropout(z, p)
        else:
            out, _ = self.lstm(z)
        return self.head(out[:, -1])

    def _inputs_dropout(self, z: torch.Tensor, p: float) -> torch.Tensor:
        """``(B, T, D)`` → ``(B, T, H)``: the LSTM layer by layer (``nn.LSTM``'s own kernel),
        each layer's inputs dropped elementwise at every time step, as Chainer's
        ``NStepLSTM`` does (``torch``'s global generator draws the masks)."""
        h = z
        zeros = z.new_zeros(1, z.shape[0], self.lstm.hidden_size)
        for layer in range(self.lstm.num_layers):
            h = nn.functional.dropout(h, p, training=True)
            weights = [getattr(self.lstm, f"{n}_l{layer}") for n in _LSTM_WEIGHTS]
            h = torch._VF.lstm(h, (zeros, zeros), weights, True, 1, 0.0, True, False, True)[0]
        return h

    def inputs_and_targets(self, history, action, next_state):
        x = _last_states(history, self.history_length, self.kind)
        y = np.asarray(next_state, dtype=np.float32)
        return x, y if self.target is None else y[:, self.target]
