"""The CLI: bad input gets one line naming the file or value, exit 2, nothing written."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from rse.cli import main
from rse.demos import Demos


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``python -m rse ARGS``; ``env``: variables added to this process's environment."""
    return subprocess.run(
        [sys.executable, "-m", "rse", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=None if env is None else {**os.environ, **env},
    )


def _one_error_line(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


def _bad_demos(tmp_path, kind: str):
    path = tmp_path / f"{kind}.npz"
    good = Demos.from_trajectories([np.zeros((5, 9)), np.ones((4, 9))])
    if kind == "truncated":
        good.save(tmp_path / "good.npz")
        blob = (tmp_path / "good.npz").read_bytes()
        path.write_bytes(blob[:100])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "nan":
        states = np.zeros((9, 9))
        states[2, 3] = np.nan
        np.savez(path, states=states, lengths=np.array([5, 4]))
    elif kind == "inf":
        states = np.zeros((9, 9))
        states[2, 3] = np.inf
        np.savez(path, states=states, lengths=np.array([5, 4]))
    elif kind == "wrong_size":
        Demos.from_trajectories([np.zeros((5, 4))]).save(path)
    return path


@pytest.mark.parametrize(
    "kind, message",
    [
        ("missing", "not found"),
        ("truncated", "unreadable or truncated"),
        ("empty", "unreadable or truncated"),
        ("nan", "NaN or inf"),
        ("inf", "NaN or inf"),
        ("wrong_size", r"states have shape (4,), the environment's are (9,)"),
    ],
)
def test_fit_rejects_bad_demos(tmp_path, kind, message, capsys):
    path = tmp_path / "missing.npz" if kind == "missing" else _bad_demos(tmp_path, kind)
    out = tmp_path / "model.pt"
    code = main(["fit", "gm", "--demos", str(path), "--out", str(out), "--state-size", "9"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("error: ") and len(err.splitlines()) == 1
    assert str(path) in err and message in err
    assert not out.exists()


@pytest.mark.integration
def test_fit_checks_state_size_against_env(tmp_path):
    path = _bad_demos(tmp_path, "wrong_size")
    line = _one_error_line(
        run_cli(
            "fit",
            "gm",
            "--demos",
            str(path),
            "--out",
            str(tmp_path / "m.pt"),
            "--env",
            "rse/ReacherFixed-v0",
        )
    )
    assert str(path) in line and "(9,)" in line
    assert not (tmp_path / "m.pt").exists()
    line = _one_error_line(
        run_cli(
            "fit",
            "gm",
            "--demos",
            str(path),
            "--out",
            str(tmp_path / "m.pt"),
            "--env",
            "rse/Nope-v0",
        )
    )
    assert "rse/Nope-v0" in line


def test_fit_writes_a_loadable_model(tmp_path, expert_demos):
    expert_demos.save(tmp_path / "d.npz")
    out = tmp_path / "gm.pt"
    code = main(
        ["fit", "gm", "--demos", str(tmp_path / "d.npz"), "--out", str(out), "--epochs", "1"]
    )
    assert code == 0
    from rse.models import load_state_model

    assert load_state_model(out).kind == "gm"


@pytest.mark.parametrize(
    "args, named",
    [
        (["run", "reacher_moon", "--profile", "smoke"], "reacher_moon"),
        (["run", "reacher_fixed", "--profile", "huge"], "huge"),
        (["run", "reacher_fixed", "--profile", "smoke", "--seeds", "0"], "--seeds"),
        (["run", "reacher_fixed", "--profile", "smoke", "--rewards", "dense,gmm"], "gmm"),
        (["fit", "vae", "--demos", "x.npz", "--out", "y.pt"], "x.npz"),
        (["status", "reacher_moon"], "reacher_moon"),
        (
            ["run", "reacher_fixed", "--profile", "smoke", "--set", "agent_epsiodes=3"],
            "agent_epsiodes",
        ),
        (["run", "reacher_fixed", "--profile", "smoke", "--set", "ddpg.lr=1e-4"], "'lr'"),
        (["run", "reacher_fixed", "--profile", "smoke", "--set", "agent_episodes=many"], "int"),
        (["run", "reacher_fixed", "--profile", "smoke", "--set", "agent_episodes"], "FIELD=VALUE"),
    ],
)
@pytest.mark.integration
def test_bad_names_exit_2_and_write_nothing(tmp_path, args, named):
    results = tmp_path / "results"
    extra = ["--results", str(results)] if args[0] in ("run", "status") else []
    line = _one_error_line(run_cli(*args, *extra))
    assert named in line
    assert not results.exists()


@pytest.mark.integration
def test_unknown_kind_named(tmp_path, expert_demos):
    expert_demos.save(tmp_path / "d.npz")
    line = _one_error_line(
        run_cli("fit", "vae", "--demos", str(tmp_path / "d.npz"), "--out", str(tmp_path / "m.pt"))
    )
    assert "'vae'" in line
    assert not (tmp_path / "m.pt").exists()


@pytest.mark.integration
def test_status_lists_pending_runs(tmp_path):
    proc = run_cli(
        "status", "reacher_fixed", "--profile", "smoke", "--seeds", "2", "--results", str(tmp_path)
    )
    assert proc.returncode == 0, proc.stderr
    assert "pending      dense/seed-1" in proc.stdout
    assert "0/" in proc.stdout


@pytest.mark.slow
def test_run_trains_only_the_rewards_asked(tmp_path):
    """``--rewards`` trains the curves of the rewards named (after the steps every curve
    needs) and leaves the others pending."""
    from rse import pipeline
    from rse.configs import make_config

    code = main(
        [
            "run",
            "reacher_fixed",
            "--profile",
            "smoke",
            "--seeds",
            "1",
            "--rewards",
            "sparse",
            "--results",
            str(tmp_path),
        ]
    )
    assert code == 0
    store = pipeline.store_for(make_config("reacher_fixed", "smoke"), "smoke", tmp_path)
    done = {
        v.name
        for v in make_config("reacher_fixed", "smoke").variants
        if store.is_done(pipeline.run_name(v, 0))
    }
    assert done == {"sparse"}
    assert store.is_done("checks/rewards")


def test_plan_writes_once_and_refuses_a_bad_budget(tmp_path, capsys):
    """`rse plan` on the committed Flappy store writes its plan; a second call and a
    negative budget are one error line each, exit 2, the plan left as it was."""
    assert main(["plan", "flappy", "--budget", "-1", "--out", str(tmp_path)]) == 2
    assert "--budget" in capsys.readouterr().err and not list(tmp_path.iterdir())
    assert main(["plan", "flappy", "--budget", "6", "--out", str(tmp_path)]) == 0
    written = (tmp_path / "flappy.json").read_text()
    assert main(["plan", "flappy", "--budget", "100", "--out", str(tmp_path)]) == 2
    assert "written once" in capsys.readouterr().err
    assert (tmp_path / "flappy.json").read_text() == written


def test_set_overrides_a_field_checked_against_its_type():
    """``--set`` gives :func:`make_config`'s overrides: JSON values in the field's type (an
    integer for a float), agent settings by ``SETTINGS.FIELD``, and a store of its own
    hash; a wrong type or an unknown field is refused, naming the item."""
    from rse import pipeline
    from rse.configs import make_config, parse_overrides
    from rse.errors import RseInputError

    sets = ["agent_episodes=7", "ddpg.learning_rate=1", "ddpg.batch_size=64"]
    overrides = parse_overrides("reacher_fixed", "smoke", sets)
    assert overrides == {"agent_episodes": 7, "ddpg": {"learning_rate": 1.0, "batch_size": 64}}
    assert isinstance(overrides["ddpg"]["learning_rate"], float)
    config = make_config("reacher_fixed", "smoke", **overrides)
    assert config.agent_episodes == 7 and config.ddpg.learning_rate == 1.0
    smoke = make_config("reacher_fixed", "smoke")
    assert config.ddpg.gamma == smoke.ddpg.gamma  # the other settings stay the profile's
    assert parse_overrides("reacher_fixed", "smoke", []) == {}
    assert config.hash() != smoke.hash()
    store = pipeline.store_for(config, "smoke", "/tmp/x")
    assert store.dir.name == f"smoke-{config.hash()}"
    for bad, named in [
        ("agent_episodes=7.5", "int"),
        ("agent_episodes=true", "int"),
        ("ddpg=3", "DDPGSettings"),
        ("experiment=x", "no config field"),
    ]:
        with pytest.raises(RseInputError, match=named):
            parse_overrides("reacher_fixed", "smoke", [bad])
