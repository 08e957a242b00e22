"""State-only expert demonstrations (the τ of paper §3.2)."""

from __future__ import annotations

import hashlib
import io
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rse.atomic_write import write_atomically
from rse.errors import RseInputError


def _episodes(arrays: object, what: str, source: str) -> tuple:
    """``arrays`` as a tuple of per-episode arrays: a list or tuple of them (one array of
    every state, or ``None``, is an input error)."""
    if isinstance(arrays, (str, bytes, np.ndarray)) or not isinstance(arrays, Sequence):
        raise RseInputError(
            f"{source}: {what} must be a list of per-episode arrays, got {type(arrays).__name__}"
        )
    return tuple(arrays)


def _check_episodes(
    arrays: Sequence[np.ndarray], what: str, source: str
) -> tuple[tuple[int, ...], list[np.ndarray]]:
    out = []
    shape: tuple[int, ...] | None = None
    for i, a in enumerate(arrays):
        a = np.asarray(a)
        if a.ndim < 2:
            raise RseInputError(
                f"{source}: {what} of episode {i} has shape {a.shape}; expected (T, *shape)"
            )
        if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
            kind = "complex" if np.issubdtype(a.dtype, np.complexfloating) else "non-numeric"
            raise RseInputError(f"{source}: {what} of episode {i} has {kind} dtype {a.dtype}")
        if shape is None:
            shape = a.shape[1:]
        elif a.shape[1:] != shape:
            raise RseInputError(
                f"{source}: {what} of episode {i} have shape {a.shape[1:]}, episode 0 has {shape}"
            )
        # frames stay uint8 (a quarter of the memory); everything else is float32, checked
        # after the cast (a float64 beyond float32's range becomes inf)
        if a.dtype != np.uint8:
            with np.errstate(over="ignore"):
                a = a.astype(np.float32, copy=False)
        if not np.all(np.isfinite(a)):
            raise RseInputError(f"{source}: {what} of episode {i} contain NaN or inf (as float32)")
        out.append(a)
    assert shape is not None
    return shape, out


def _shape(state_shape: object, source: object) -> tuple[int, ...] | None:
    """A state shape given as a tuple of ints (or one int, a vector's size)."""
    if state_shape is None:
        return None
    if isinstance(state_shape, (int, np.integer)) and not isinstance(state_shape, bool):
        state_shape = (int(state_shape),)
    try:
        shape = tuple(int(d) for d in state_shape)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise RseInputError(
            f"{source}: state_shape must be a tuple of sizes, got {state_shape!r}"
        ) from None
    if any(d < 1 for d in shape):
        raise RseInputError(f"{source}: state_shape must be positive sizes, got {shape}")
    return shape


def _index(tree: object, t: int) -> object:
    """Step ``t`` of a Minari episode's structured observations (dicts and tuples of
    arrays with the step first), in the structure of one observation."""
    if isinstance(tree, dict):
        return {k: _index(v, t) for k, v in tree.items()}
    if isinstance(tree, tuple):
        return tuple(_index(v, t) for v in tree)
    return tree[t]


def history_windows(items: np.ndarray, n: int) -> np.ndarray:
    """The last ``n`` items up to each item, oldest first, the first item repeated
    before the start (as the reward wrappers and the envs' frame stacks do at reset):
    ``(T, *shape)`` → ``(T, n, *shape)``."""
    padded = np.concatenate([np.repeat(items[:1], n - 1, axis=0), items])
    return padded[np.arange(len(items))[:, None] + np.arange(n)[None, :]]


@dataclass(frozen=True, eq=False)
class Demos:
    """State-only trajectories, with the actions that produced them when known.

    Attributes:
        states: ``n_episodes`` arrays, episode ``i`` shaped ``(T_i + 1, *state_shape)``:
            ``s_0 … s_{T_i}``, float32.
        actions: ``None``, or ``n_episodes`` arrays shaped ``(T_i, *action_shape)`` where
            ``actions[i][t]`` led from ``states[i][t]`` to ``states[i][t + 1]``; scalar
            actions given as ``(T_i,)`` (a ``Discrete`` space's) are kept as
            ``(T_i, 1)``. The paper's methods never read them; behaviour cloning and "GM
            with action" (eq. 11) do.
        source: where the demonstrations came from, for error messages.
        positions: ``None``, or ``n_episodes`` arrays shaped ``(T_i + 1, k)``: a measured
            part ``s'`` of each state that the observation does not hold as numbers,
            such as the bird's absolute position in Flappy Bird (eq. 22), float32.
        seeds: ``None``, or the reset seed of each episode (``n_episodes`` ints), so
            that an episode can be checked against its env (its first state is
            ``reset(seed)``'s observation; its actions replay its states).

    States are float32, except uint8 frames, which stay uint8.
    Built through :meth:`from_trajectories` or :meth:`load`, both of which validate: at
    least one episode, every episode at least two states, one state shape, finite values.
    """

    states: tuple[np.ndarray, ...]
    actions: tuple[np.ndarray, ...] | None = None
    source: str = "demos"
    positions: tuple[np.ndarray, ...] | None = None
    seeds: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", _episodes(self.states, "states", self.source))
        if len(self.states) == 0:
            raise RseInputError(f"{self.source}: no episodes")
        shape, states = _check_episodes(self.states, "states", self.source)
        for i, s in enumerate(states):
            if len(s) < 2:
                raise RseInputError(
                    f"{self.source}: episode {i} has {len(s)} state(s); at least 2 are needed"
                )
        object.__setattr__(self, "states", tuple(states))
        if self.actions is not None:
            if len(self.actions) != len(states):
                raise RseInputError(
                    f"{self.source}: {len(self.actions)} action episodes for {len(states)} "
                    "state episodes"
                )
            raw = _episodes(self.actions, "actions", self.source)
            if all(np.ndim(a) == 1 for a in raw):  # scalar actions (T,): discrete ones
                raw = tuple(np.asarray(a).reshape(-1, 1) for a in raw)
            _, actions = _check_episodes(raw, "actions", self.source)
            for i, (s, a) in enumerate(zip(states, actions)):
                if len(a) != len(s) - 1:
                    raise RseInputError(
                        f"{self.source}: episode {i} has {len(s)} states but {len(a)} actions; "
                        "expected one action fewer than states"
                    )
            object.__setattr__(self, "actions", tuple(actions))
        if self.positions is not None:
            if len(self.positions) != len(states):
                raise RseInputError(
                    f"{self.source}: {len(self.positions)} position episodes for "
                    f"{len(states)} state episodes"
                )
            _, positions = _check_episodes(self.positions, "positions", self.source)
            for i, (s, p) in enumerate(zip(states, positions)):
                if len(p) != len(s):
                    raise RseInputError(
                        f"{self.source}: episode {i} has {len(s)} states but {len(p)} positions"
                    )
            object.__setattr__(self, "positions", tuple(p.astype(np.float32) for p in positions))
        if self.seeds is not None:
            seeds = np.asarray(self.seeds)
            if seeds.shape != (len(states),) or not np.issubdtype(seeds.dtype, np.integer):
                raise RseInputError(
                    f"{self.source}: seeds must be one integer per episode ({len(states)}), "
                    f"got shape {seeds.shape} of {seeds.dtype}"
                )
            object.__setattr__(self, "seeds", tuple(int(x) for x in seeds))

    # -- construction -------------------------------------------------------------
    @classmethod
    def from_trajectories(
        cls,
        states: Sequence[np.ndarray],
        actions: Sequence[np.ndarray] | None = None,
        source: str = "demos",
        positions: Sequence[np.ndarray] | None = None,
        seeds: Sequence[int] | None = None,
    ) -> Demos:
        """Validated demonstrations from per-episode arrays (see the class docstring)."""
        return cls(
            _episodes(states, "states", source),
            None if actions is None else _episodes(actions, "actions", source),
            source,
            None if positions is None else _episodes(positions, "positions", source),
            None if seeds is None else tuple(seeds),
        )

    @classmethod
    def from_imitation(
        cls, trajectories: Sequence[object], source: str = "imitation trajectories"
    ) -> Demos:
        """Demonstrations from trajectories as the ``imitation`` library keeps them
        (``imitation.data.types.Trajectory``, or anything with an ``obs`` array
        ``(T + 1, *state_shape)`` and, optionally, ``acts`` ``(T, *action_shape)``).
        Only the states are needed; the actions are kept where every trajectory has
        them. A trajectory of ``Dict`` observations is an error naming its keys
        (flatten them first, e.g. with gymnasium's ``FlattenObservation``)."""
        states, actions = [], []
        for i, t in enumerate(_episodes(trajectories, "trajectories", source)):
            obs = getattr(t, "obs", None)
            if obs is None:
                raise RseInputError(f"{source}: trajectory {i} has no 'obs'")
            if isinstance(obs, dict) or hasattr(obs, "keys"):
                keys = ", ".join(map(str, obs.keys()))
                raise RseInputError(
                    f"{source}: trajectory {i} has Dict observations (keys {keys}); flatten "
                    "them into one array per state first"
                )
            states.append(np.asarray(obs))
            acts = getattr(t, "acts", None)
            actions.append(None if acts is None else np.asarray(acts))
        keep = all(a is not None for a in actions)
        return cls.from_trajectories(states, actions if keep else None, source=source)

    @classmethod
    def from_minari(cls, dataset: object, flatten: bool = False) -> Demos:
        """Demonstrations from a Minari dataset (``minari.MinariDataset``, or the id of
        one already on this machine: ``minari.load_dataset(id)``, which downloads
        nothing). Each episode's ``observations`` ``(T + 1, *state_shape)`` become its
        states and its ``actions`` ``(T, *action_shape)`` its actions; the source names
        the dataset's id.

        ``Dict``/``Tuple`` observations are an error naming the keys unless ``flatten``:
        then each observation is flattened with ``gymnasium.spaces.flatten`` of the
        dataset's observation space (what ``FlattenObservation`` gives the env), so the
        env must be wrapped the same way. Needs the ``minari`` extra (with h5py;
        ``environment-extras.lock``)."""
        try:
            import minari
        except ImportError as e:
            raise RseInputError(
                "Minari datasets need the minari package (pip install 'rse[minari]')"
            ) from e
        from gymnasium import spaces

        if isinstance(dataset, str):
            try:
                dataset = minari.load_dataset(dataset)
            except (FileNotFoundError, ValueError) as e:
                raise RseInputError(
                    f"minari dataset {dataset!r}: not on this machine (`minari download "
                    f"{dataset}` fetches a remote one)"
                ) from e
        source = f"minari:{dataset.spec.dataset_id}"
        space = dataset.observation_space
        structured = isinstance(space, spaces.Dict | spaces.Tuple)
        if structured and not flatten:
            keys = ", ".join(
                map(
                    str,
                    space.spaces.keys()
                    if isinstance(space, spaces.Dict)
                    else range(len(space.spaces)),
                )
            )
            raise RseInputError(
                f"{source}: {type(space).__name__} observations (keys {keys}); pass "
                "flatten=True (--flatten) to flatten them as gymnasium's FlattenObservation does"
            )
        states, actions = [], []
        for episode in dataset.iterate_episodes():
            obs = episode.observations
            if structured:
                n = len(episode.rewards) + 1  # (actions may be a Dict too)
                obs = np.stack([spaces.flatten(space, _index(obs, t)) for t in range(n)])
            states.append(np.asarray(obs))
            acts = episode.actions
            actions.append(None if isinstance(acts, dict | tuple) else np.asarray(acts))
        keep = all(a is not None for a in actions)
        return cls.from_trajectories(states, actions if keep else None, source=source)

    @classmethod
    def load(cls, path: str | os.PathLike, state_shape: tuple[int, ...] | None = None) -> Demos:
        """Load a ``.npz`` written by :meth:`save` (no pickles are read).

        Args:
            path: the file.
            state_shape: if given, the state shape the caller's environment produces;
                a mismatch is an error that names the file.
        """
        path = Path(path)
        if not path.is_file():
            raise RseInputError(f"{path}: demonstrations file not found")
        state_shape = _shape(state_shape, path)
        try:
            loaded = np.load(path, allow_pickle=False)
            if not isinstance(loaded, np.lib.npyio.NpzFile):  # a plain .npy array
                raise RseInputError(
                    f"{path}: not a demonstrations file (a single array, not an .npz archive)"
                )
            with loaded as f:
                if "states" not in f or "lengths" not in f:
                    raise RseInputError(f"{path}: not a demonstrations file (no states/lengths)")
                flat, lengths = f["states"], f["lengths"]
                flat_actions = f["actions"] if "actions" in f else None
                flat_positions = f["positions"] if "positions" in f else None
                seeds = f["seeds"] if "seeds" in f else None
        except RseInputError:
            raise
        except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
            raise RseInputError(f"{path}: unreadable or truncated demonstrations file ({e})") from e
        if lengths.ndim != 1 or len(lengths) == 0:
            raise RseInputError(f"{path}: no episodes")
        if not np.issubdtype(lengths.dtype, np.integer):
            raise RseInputError(f"{path}: lengths must be integers, got {lengths.dtype}")
        if flat.ndim < 2:
            raise RseInputError(
                f"{path}: states have shape {flat.shape}; expected (N, *state_shape)"
            )
        if np.any(lengths < 2) or int(lengths.sum()) != len(flat):
            raise RseInputError(f"{path}: episode lengths do not match the stored states")
        bounds = np.cumsum(lengths)[:-1]
        states = np.split(flat, bounds)
        actions = None
        if flat_actions is not None:
            if len(flat_actions) != int((lengths - 1).sum()):
                raise RseInputError(f"{path}: number of actions does not match the states")
            actions = np.split(flat_actions, np.cumsum(lengths - 1)[:-1])
        positions = None
        if flat_positions is not None:
            if len(flat_positions) != len(flat):
                raise RseInputError(f"{path}: number of positions does not match the states")
            positions = np.split(flat_positions, bounds)
        demos = cls.from_trajectories(
            states, actions, source=str(path), positions=positions, seeds=seeds
        )
        if state_shape is not None and demos.state_shape != tuple(state_shape):
            raise RseInputError(
                f"{path}: states have shape {demos.state_shape}, the environment's are "
                f"{tuple(state_shape)}"
            )
        return demos

    def save(self, path: str | os.PathLike) -> None:
        """Write an ``.npz`` atomically (a temporary file renamed into place)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {
            "states": np.concatenate(self.states),
            "lengths": np.array([len(s) for s in self.states], dtype=np.int64),
        }
        if self.actions is not None:
            arrays["actions"] = np.concatenate(self.actions)
        if self.positions is not None:
            arrays["positions"] = np.concatenate(self.positions)
        if self.seeds is not None:
            arrays["seeds"] = np.array(self.seeds, dtype=np.int64)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)  # frames compress well
        write_atomically(path, buffer.getbuffer())

    # -- views --------------------------------------------------------------------
    @property
    def n_episodes(self) -> int:
        return len(self.states)

    @property
    def n_transitions(self) -> int:
        return sum(len(s) - 1 for s in self.states)

    @property
    def state_shape(self) -> tuple[int, ...]:
        return tuple(self.states[0].shape[1:])

    @property
    def action_shape(self) -> tuple[int, ...] | None:
        return None if self.actions is None else tuple(self.actions[0].shape[1:])

    def subset(self, n_episodes: int, seed: int) -> Demos:
        """``n_episodes`` episodes drawn without replacement (τ^1k from τ^2k in §4.1.1)."""
        if not 1 <= n_episodes <= self.n_episodes:
            raise RseInputError(
                f"{self.source}: cannot take {n_episodes} of {self.n_episodes} episodes"
            )
        idx = np.sort(
            np.random.default_rng(seed).choice(self.n_episodes, n_episodes, replace=False)
        )
        actions = None if self.actions is None else [self.actions[i] for i in idx]
        positions = None if self.positions is None else [self.positions[i] for i in idx]
        return Demos.from_trajectories(
            [self.states[i] for i in idx],
            actions,
            source=f"{self.source}[{n_episodes} episodes]",
            positions=positions,
            seeds=None if self.seeds is None else [self.seeds[i] for i in idx],
        )

    def all_states(self) -> np.ndarray:
        """Every state of every episode, ``(sum_i (T_i + 1), *state_shape)``."""
        return np.concatenate(self.states)

    def transitions(self, history: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Windows of history for sequence models.

        Args:
            history: ``n``, the number of states the model sees, ``s_{t-n+1} … s_t``. At
                the start of an episode the window is padded by repeating ``s_0``, as the
                reward wrappers do online.

        Returns:
            ``(windows, next_states, actions)`` shaped ``(N, n, *state_shape)``,
            ``(N, *state_shape)`` and ``(N, *action_shape)`` (or ``None``), with
            ``N = n_transitions``; ``actions[k]`` led from ``windows[k, -1]`` to
            ``next_states[k]``.
        """
        if history < 1:
            raise RseInputError(f"history must be at least 1, got {history}")
        windows, nexts = [], []
        for s in self.states:
            windows.append(history_windows(s[:-1], history))
            nexts.append(s[1:])
        actions = None if self.actions is None else np.concatenate(self.actions)
        return np.concatenate(windows), np.concatenate(nexts), actions

    def next_positions(self) -> np.ndarray:
        """``s'_{t+1}`` of every transition, ``(n_transitions, k)``, in the order of
        :meth:`transitions`."""
        if self.positions is None:
            raise RseInputError(f"{self.source}: the demonstrations have no positions")
        return np.concatenate([p[1:] for p in self.positions])

    def checksum(self) -> str:
        """sha256 of the states, actions, positions and seeds, to check a regeneration."""
        h = hashlib.sha256()
        for s in self.states:
            h.update(np.ascontiguousarray(s).tobytes())
        for a in self.actions or ():
            h.update(np.ascontiguousarray(a).tobytes())
        for p in self.positions or ():
            h.update(np.ascontiguousarray(p).tobytes())
        if self.seeds is not None:
            h.update(np.array(self.seeds, dtype=np.int64).tobytes())
        return h.hexdigest()

    def __repr__(self) -> str:
        return (
            f"Demos({self.n_episodes} episodes, {self.n_transitions} transitions, "
            f"state_shape={self.state_shape}, actions={self.actions is not None}, "
            f"positions={self.positions is not None})"
        )
