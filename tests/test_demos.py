import numpy as np
import pytest

from rse.demos import Demos
from rse.errors import RseInputError


def _demos(n=3, t=5, d=4, actions=True):
    rng = np.random.default_rng(0)
    states = [rng.normal(size=(t + i, d)) for i in range(n)]
    acts = [rng.normal(size=(t + i - 1, 2)) for i in range(n)] if actions else None
    return Demos.from_trajectories(states, acts)


def test_save_load_round_trip(tmp_path):
    demos = _demos()
    demos.save(tmp_path / "d.npz")
    back = Demos.load(tmp_path / "d.npz", state_shape=(4,))
    assert back.n_episodes == 3 and back.checksum() == demos.checksum()
    for a, b in zip(demos.states, back.states):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(demos.actions, back.actions):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "states, message",
    [
        ([], "no episodes"),
        ([np.zeros((1, 3))], "at least 2"),
        ([np.zeros((4, 3)), np.zeros((4, 2))], "shape"),
        ([np.array([[0.0, np.nan], [1.0, 2.0]])], "NaN or inf"),
        ([np.array([[0.0, np.inf], [1.0, 2.0]])], "NaN or inf"),
        ([np.zeros(4)], "expected"),
    ],
)
def test_rejects_bad_trajectories(states, message):
    with pytest.raises(RseInputError, match=message):
        Demos.from_trajectories(states)


def test_rejects_mismatched_actions():
    with pytest.raises(RseInputError, match="one action fewer"):
        Demos.from_trajectories([np.zeros((4, 3))], [np.zeros((4, 2))])


def test_load_missing(tmp_path):
    with pytest.raises(RseInputError, match=r"nope\.npz: demonstrations file not found"):
        Demos.load(tmp_path / "nope.npz")


def test_load_truncated(tmp_path):
    _demos().save(tmp_path / "d.npz")
    blob = (tmp_path / "d.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(RseInputError, match="cut.npz: unreadable or truncated"):
        Demos.load(tmp_path / "cut.npz")


def test_load_empty_file(tmp_path):
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(RseInputError, match="empty.npz"):
        Demos.load(tmp_path / "empty.npz")


def test_load_zero_episodes(tmp_path):
    np.savez(tmp_path / "z.npz", states=np.zeros((0, 4)), lengths=np.zeros(0, dtype=int))
    with pytest.raises(RseInputError, match="z.npz: no episodes"):
        Demos.load(tmp_path / "z.npz")


def test_load_nan(tmp_path):
    states = np.zeros((6, 4))
    states[3, 1] = np.nan
    np.savez(tmp_path / "n.npz", states=states, lengths=np.array([3, 3]))
    with pytest.raises(RseInputError, match="n.npz: states of episode 1 contain NaN"):
        Demos.load(tmp_path / "n.npz")


def test_load_wrong_state_size(tmp_path):
    _demos(d=4).save(tmp_path / "d.npz")
    with pytest.raises(RseInputError, match=r"d.npz: states have shape \(4,\).*\(9,\)"):
        Demos.load(tmp_path / "d.npz", state_shape=(9,))


def test_load_refuses_pickles(tmp_path):
    obj = np.empty(2, dtype=object)
    np.savez(tmp_path / "p.npz", states=obj, lengths=np.array([2]))
    with pytest.raises(RseInputError, match="p.npz"):
        Demos.load(tmp_path / "p.npz")


def test_subset_is_seeded_and_without_replacement():
    demos = _demos(n=10)
    a, b = demos.subset(4, seed=1), demos.subset(4, seed=1)
    assert a.checksum() == b.checksum() and a.n_episodes == 4
    ids = {s.shape[0] for s in a.states}  # episode lengths are distinct here
    assert len(ids) == 4
    with pytest.raises(RseInputError, match="cannot take 11"):
        demos.subset(11, seed=0)


def test_history_windows():
    s = np.arange(10, dtype=np.float32).reshape(5, 2)  # s_0 … s_4
    demos = Demos.from_trajectories([s])
    windows, nexts, actions = demos.transitions(history=3)
    assert windows.shape == (4, 3, 2) and nexts.shape == (4, 2) and actions is None
    np.testing.assert_array_equal(windows[0], [s[0], s[0], s[0]])  # padded with s_0
    np.testing.assert_array_equal(windows[3], [s[1], s[2], s[3]])
    np.testing.assert_array_equal(nexts, s[1:])
    with pytest.raises(RseInputError, match="history"):
        demos.transitions(history=0)


def test_demos_from_imitation_style_trajectories():
    """Trajectories as the imitation library keeps them: ``obs`` one longer than
    ``acts``; Dict observations are an error naming their keys."""
    from types import SimpleNamespace

    from rse.errors import RseInputError

    rng = np.random.default_rng(0)
    trajs = [
        SimpleNamespace(obs=rng.normal(size=(n + 1, 3)), acts=rng.normal(size=(n, 1)))
        for n in (5, 8)
    ]
    demos = Demos.from_imitation(trajs)
    assert demos.n_transitions == 13 and demos.action_shape == (1,)
    np.testing.assert_array_equal(demos.states[1], trajs[1].obs.astype(np.float32))
    no_acts = Demos.from_imitation([SimpleNamespace(obs=t.obs) for t in trajs])
    assert no_acts.actions is None and no_acts.n_episodes == 2
    with pytest.raises(RseInputError, match="keys pos, vel"):
        Demos.from_imitation(
            [SimpleNamespace(obs={"pos": np.zeros((3, 2)), "vel": np.zeros((3, 1))})]
        )
    with pytest.raises(RseInputError, match="has no 'obs'"):
        Demos.from_imitation([SimpleNamespace(states=np.zeros((3, 2)))])


def test_scalar_discrete_actions_are_kept_as_one_column(tmp_path):
    """A ``Discrete`` space's actions as ``(T,)`` per episode (CartPole's, imitation's
    ``acts``) are accepted and kept as ``(T, 1)``, as the pipeline records them."""
    states = [np.zeros((5, 4), np.float32), np.ones((3, 4), np.float32)]
    demos = Demos.from_trajectories(states, [np.array([0, 1, 1, 0]), np.array([1, 0])])
    assert [a.shape for a in demos.actions] == [(4, 1), (2, 1)]
    assert demos.actions[0][:, 0].tolist() == [0, 1, 1, 0]
    demos.save(tmp_path / "d.npz")
    assert [a.shape for a in Demos.load(tmp_path / "d.npz").actions] == [(4, 1), (2, 1)]
    with pytest.raises(RseInputError, match="one action fewer"):
        Demos.from_trajectories(states, [np.array([0, 1, 1]), np.array([1, 0])])
