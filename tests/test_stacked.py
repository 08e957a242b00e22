"""K state models fitted at once (rse.models.stacked): each as it would be fitted alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rse.demos import Demos
from rse.errors import RseInputError
from rse.models import FitJob, fit_state_model, fit_state_models, load_state_model
from rse.models.stacked import shape_key

SMALL = {
    "gm": {"hidden": [24, 16, 24]},
    "ns": {"hidden": [24, 16, 24]},
    "fm": {"hidden": [24, 16, 24]},
    "lstm": {"history": 3, "units": 12, "layers": 2, "dense": 8, "dropout": 0.3},
}
COMMON = {"epochs": 2, "batch_size": 16}


def demos(seed: int = 0, episodes: int = 3, steps: int = 40) -> Demos:
    rng = np.random.default_rng(seed)
    states = [
        np.cumsum(rng.normal(size=(steps, 5)), 0).astype(np.float32) * 0.1 for _ in range(episodes)
    ]
    actions = [rng.normal(size=(steps - 1, 2)).astype(np.float32) for _ in range(episodes)]
    return Demos.from_trajectories(states, actions)


def params(model) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in model.state_dict().items()}


def assert_bitwise(a, b) -> None:
    pa, pb = params(a), params(b)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert np.array_equal(pa[k], pb[k]), k


@pytest.mark.parametrize("kind", list(SMALL))
def test_a_stacked_fit_is_the_single_fit_up_to_summation_order(kind):
    """The stacked fit runs the single fit's arithmetic (same initial weights, minibatch
    order, dropout masks, Adam): only the order of sums differs (batched matmuls against
    nn.Linear/nn.LSTM kernels, and fused Adam rounding a tensor's vector body and tail
    differently), a few float32 ulps a step that grow over the steps. Measured: at most
    1.8e-5 relative (the NS); 1e-4 covers it and fails on any real difference (another
    order, mask or initialization moves parameters by 1e-2 or more)."""
    d = demos()
    hyper = {**SMALL[kind], **COMMON}
    single = fit_state_model(kind, d, seed=3, progress=False, **hyper)
    stacked = fit_state_model(kind, d, seed=3, progress=False, fitter="stacked", **hyper)
    assert stacked.hyper["fitter"] == "stacked" and "fitter" not in single.hyper
    ps, pk = params(single), params(stacked)
    for k in ps:
        scale = np.abs(ps[k]).max() + 1e-12
        assert np.abs(ps[k] - pk[k]).max() / scale < 1e-4, k
    assert np.allclose(single.hyper["losses"], stacked.hyper["losses"], rtol=1e-4)
    # another seed is far from it: the tolerance separates a real difference
    other = fit_state_model(kind, d, seed=4, progress=False, **hyper)
    po = params(other)
    assert max(np.abs(ps[k] - po[k]).max() / (np.abs(ps[k]).max() + 1e-12) for k in ps) > 1e-2


def assert_close(a, b, rtol: float) -> None:
    pa, pb = params(a), params(b)
    for k in pa:
        assert np.abs(pa[k] - pb[k]).max() <= rtol * (np.abs(pa[k]).max() + 1e-12), k


@pytest.mark.parametrize("kind", ["gm", "lstm"])
def test_a_model_has_the_same_bits_at_any_place_in_any_batch(kind):
    """In batches of two or more a model's bits depend neither on its place nor on its
    batch-mates' number, seeds or data (each model's slice of a stacked tensor is padded to
    64 floats, so fused Adam rounds it alike wherever it sits). Alone it agrees to the last
    bits only: torch's bmm of a single matrix takes another kernel for some shapes
    (measured on an AMD EPYC with AVX-512: the first LSTM layer's weight gradient, whose
    product is 5 rows deep, differs by an ulp)."""
    d = demos()
    hyper = {**SMALL[kind], **COMMON}
    pair = fit_state_models([FitJob(kind, d, s, hyper) for s in (1, 5)], progress=False)[0]
    three = fit_state_models([FitJob(kind, d, s, hyper) for s in (5, 1, 7)], progress=False)
    assert_bitwise(pair, three[1])
    # a batch-mate's seed and data changed: model 1 unchanged
    other = fit_state_models(
        [FitJob(kind, demos(9), 8, hyper), FitJob(kind, d, 1, hyper)], progress=False
    )
    assert_bitwise(pair, other[1])
    assert not np.array_equal(params(three[0])["in_mean"], params(other[0])["in_mean"])
    alone = fit_state_models([FitJob(kind, d, 1, hyper)], progress=False)[0]
    assert_close(alone, pair, 1e-5)


def test_lstm_readings_of_the_dropout_fit_together_and_differ():
    d = demos()
    base = {**SMALL["lstm"], **COMMON}
    jobs = [
        FitJob("lstm", d, 0, {**base, "dropout_at": at, "residual": residual})
        for at in ("between", "inputs")
        for residual in (False, True)
    ]
    fitted = fit_state_models(jobs, progress=False)
    assert len({shape_key(m) for m in fitted}) == 1
    for job, model in zip(jobs, fitted):  # each as in any other batch
        pair = fit_state_models([FitJob("lstm", demos(5), 9, base), job], progress=False)[1]
        assert_bitwise(model, pair)
        assert model.hyper["dropout_at"] == job.hyper["dropout_at"]
    w = [params(m)["lstm.weight_ih_l0"] for m in fitted]
    assert all(not np.array_equal(w[0], x) for x in w[1:])


def test_the_single_lstm_drops_its_layers_inputs_in_training_only():
    d = demos()
    m = fit_state_model("lstm", d, progress=False, dropout_at="inputs", **SMALL["lstm"], **COMMON)
    x = torch.from_numpy(np.random.default_rng(0).normal(size=(64, 3, 5)).astype(np.float32))
    with torch.no_grad():
        eval_out = m(x)
        z = (x - m.in_mean) / m.in_std
        whole = m.head(m.lstm(z)[0][:, -1])
        layered = m.head(m._inputs_dropout(z, 0.0)[:, -1])  # p = 0: the same LSTM
        m.train()
        a, b = m(x), m(x)
    m.eval()
    assert torch.allclose(layered, whole, atol=1e-6)
    assert torch.allclose(eval_out, m.out_mean + m.out_std * whole, atol=1e-6)
    assert not torch.allclose(a, b)  # masks drawn anew
    with pytest.raises(RseInputError, match="dropout_at"):
        fit_state_model("lstm", d, progress=False, dropout_at="outputs", **SMALL["lstm"])


def test_stacked_models_are_ordinary_models_on_disk(tmp_path):
    d = demos()
    hyper = {**SMALL["ns"], **COMMON}
    fitted = fit_state_models([FitJob("ns", d, s, hyper) for s in (0, 1)], progress=False)
    x = np.random.default_rng(0).normal(size=(6, 5)).astype(np.float32)
    for i, m in enumerate(fitted):
        m.save(tmp_path / f"{i}.pt")
        back = load_state_model(tmp_path / f"{i}.pt")
        assert np.array_equal(back.predict(x), m.predict(x))
        assert back.hyper["seed"] == i


def test_a_stacked_fit_resumes_bitwise_and_a_damaged_checkpoint_starts_over(tmp_path, capsys):
    d = demos()
    hyper = {**SMALL["lstm"], **COMMON, "epochs": 3}
    full = fit_state_models([FitJob("lstm", d, s, hyper) for s in (0, 1)], progress=False)
    ck = [tmp_path / f"{s}.ckpt" for s in (0, 1)]
    # two epochs, then the third from the checkpoints
    short = {**hyper, "epochs": 2}
    fit_state_models([FitJob("lstm", d, s, short, ck[s]) for s in (0, 1)], progress=False)
    assert all(p.exists() for p in ck)
    resumed = fit_state_models([FitJob("lstm", d, s, hyper, ck[s]) for s in (0, 1)], progress=False)
    for a, b in zip(full, resumed):
        assert_bitwise(a, b)
        assert a.hyper["losses"] == b.hyper["losses"]
    # a damaged checkpoint: a warning, the fit starts over, the same bits
    ck[0].write_bytes(b"not a checkpoint")
    capsys.readouterr()
    again = fit_state_models([FitJob("lstm", d, s, hyper, ck[s]) for s in (0, 1)], progress=False)
    assert f"{ck[0]}: unreadable checkpoint" in capsys.readouterr().out
    for a, b in zip(full, again):
        assert_bitwise(a, b)


def test_a_damaged_single_fit_checkpoint_starts_the_fit_over(tmp_path, capsys):
    d = demos()
    hyper = {**SMALL["gm"], **COMMON}
    ck = tmp_path / "gm.ckpt"
    ck.write_bytes(b"\x00garbage")
    m = fit_state_model("gm", d, seed=0, progress=False, checkpoint=ck, **hyper)
    assert f"{ck}: unreadable fit checkpoint" in capsys.readouterr().out
    ref = fit_state_model("gm", d, seed=0, progress=False, **hyper)
    assert_bitwise(m, ref)
