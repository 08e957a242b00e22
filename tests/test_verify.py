"""``rse verify``: a stored run retrained as it was trained, compared bitwise."""

from __future__ import annotations

import json

import pytest

from tests.test_cli import _one_error_line, run_cli


@pytest.mark.slow
def test_a_run_is_verified_bitwise_and_a_doctored_result_is_caught(tmp_path):
    results = tmp_path / "results"
    run = run_cli(
        "run",
        "mover",
        "--profile",
        "smoke",
        "--seeds",
        "1,",
        "--rewards",
        "dense,lstm",
        "--results",
        str(results),
    )
    assert run.returncode == 0, run.stderr[-2000:]
    args = ["verify", "mover", "lstm/seed-1", "--profile", "smoke", "--results", str(results)]
    ok = run_cli(*args, "--code", "current", "--scratch", str(tmp_path / "s1"))
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert "1 batch(es) of 2 runs" in ok.stdout
    assert "bitwise   dense/seed-1" in ok.stdout and "bitwise   lstm/seed-1" in ok.stdout
    (path,) = results.glob("mover/smoke-*/lstm/seed-1/result.json")
    result = json.loads(path.read_text())
    result["score"][-1] += 1e-9  # a number doctored in its last digits
    path.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    bad = run_cli(*args, "--code", "current", "--scratch", str(tmp_path / "s2"))
    assert bad.returncode == 1, bad.stderr[-2000:]
    assert "bitwise   dense/seed-1" in bad.stdout
    (line,) = [x for x in bad.stdout.splitlines() if "DIFFERS" in x]
    assert f"lstm/seed-1: .score[{len(result['score']) - 1}]" in line
    # the cost is said first; --dry-run trains nothing
    dry = run_cli(
        "verify", "mover", "--all", "--profile", "smoke", "--results", str(results), "--dry-run"
    )
    assert dry.returncode == 0 and "1 batch(es) of 2 runs to retrain, about" in dry.stdout


@pytest.mark.integration
def test_verify_refuses_what_it_cannot_do(tmp_path):
    line = _one_error_line(
        run_cli("verify", "mover", "--profile", "smoke", "--results", str(tmp_path))
    )
    assert "give one run" in line
    line = _one_error_line(
        run_cli("verify", "mover", "gm/seed-0", "--profile", "smoke", "--results", str(tmp_path))
    )
    assert "not finished" in line
