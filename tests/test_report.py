"""The report side: claim verdicts by the written rule, on hand-made curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rse.configs import make_config
from rse.report import NEAR, VERDICTS, ClaimResult, check_claims, final_scores, verdict

#: the committed stores (``data/results``)
COMMITTED = Path(__file__).resolve().parent.parent / "data" / "results"


@pytest.mark.parametrize(
    "test, low, high, expected",
    [
        ("above", 0.05, 0.3, "reproduced"),
        ("above", -0.3, -0.01, "contradicted"),
        ("above", -0.05, 0.08, "not reproduced"),  # not meaningfully above, not below
        ("above", -0.05, 0.4, "inconclusive"),
        ("above", -0.4, 0.05, "inconclusive"),
        ("near", -0.08, 0.09, "reproduced"),
        ("near", 0.11, 0.5, "contradicted"),
        ("near", -0.6, -0.2, "contradicted"),
        ("near", -0.05, 0.3, "inconclusive"),
        ("at least", -0.09, 0.5, "reproduced"),
        ("at least", -0.5, -0.12, "contradicted"),
        ("at least", -0.3, 0.2, "inconclusive"),
    ],
)
def test_verdict_rule(test, low, high, expected):
    assert NEAR == 0.1
    assert verdict(test, low, high) == expected
    assert expected in VERDICTS


def test_verdict_rejects_bad_input():
    with pytest.raises(ValueError, match="empty"):
        verdict("above", 0.2, 0.1)
    with pytest.raises(ValueError, match="unknown"):
        verdict("beyond", 0.0, 0.1)


def _write_run(path, result: dict) -> None:
    """A finished run as the store keeps one: its result and a provenance."""
    import json

    (path / "result.json").write_text(json.dumps(result))
    (path / "provenance.json").write_text(json.dumps({"git_commit": "test", "wall_time_s": 0.0}))


def _curves(means: dict[str, float], seeds: int = 5, points: int = 9, noise: float = 0.02):
    rng = np.random.default_rng(0)
    x = np.arange(points)
    return {k: (x, m + noise * rng.standard_normal((seeds, points))) for k, m in means.items()}


def test_claims_on_hand_made_curves():
    """Mover claims: LSTM (s') far above both others: the two "above LSTM/dense" claims
    are reproduced; LSTM vs dense early equal: not reproduced."""
    config = make_config("mover", "smoke")
    curves = _curves({"dense": 0.5, "lstm": 0.5, "lstm_selected": 0.9, "lstm_unsquared": 0.0})
    by = {c.claim: c for c in check_claims(config, curves)}
    assert len(by) == len(config.claims)
    verdicts = {c.text: by[c.text].verdict for c in config.claims}
    assert verdicts["LSTM (s') (20) is above LSTM (19)"] == "reproduced"
    assert verdicts["LSTM (s') (20) is above dense (18)"] == "reproduced"
    assert verdicts["LSTM (19) reaches the target faster than dense (18)"] == "not reproduced"
    assert all(by[t].holds == (v == "reproduced") for t, v in verdicts.items())
    # the opposite ordering contradicts
    flipped = _curves({"dense": 0.9, "lstm": 0.9, "lstm_selected": 0.2, "lstm_unsquared": 0.0})
    assert {c.verdict for c in check_claims(config, flipped) if c.a == "lstm_selected"} == {
        "contradicted"
    }


def test_a_reward_that_fails_its_check_gets_no_verdict_unless_the_claim_is_its_failure():
    """Random reacher: with LSTM (16)'s and GM's rewards failing their checks, every row
    that reads LSTM (16) is "reward fails its check" with the check's words as the
    reason; "NS above sparse" keeps its verdict; a row whose claim is that GM fails
    would keep its own, were LSTM (16) to pass."""
    from rse.report import FAILS_CHECK

    config = make_config("reacher_random", "smoke")
    means = {"dense": 0.9, "sparse": 0.1, "gm": 0.2, "ns": 0.8, "fm": 0.3, "bc": 0.9}
    curves = _curves({**means, "lstm_residual": 0.85})
    failing = {"lstm_residual": "LSTM (16)'s reward fails its check (...)", "gm": "GM (14)'s ..."}
    rows = {c.claim: c for c in check_claims(config, curves, failing=failing)}
    plain = {c.claim: c for c in check_claims(config, curves)}
    fails = {c.text: c.fails for c in config.claims}
    for text, row in rows.items():
        if "LSTM (16)" in text:
            assert row.verdict == FAILS_CHECK and "LSTM (16)'s reward fails" in row.reason
        elif "gm" in (row.a, row.b) and "gm" not in fails[text]:
            assert row.verdict == FAILS_CHECK
        else:
            assert row == plain[text], text
    assert rows["NS (15) is above the sparse reward (13)"].verdict == "reproduced"
    only_gm = {c.claim: c for c in check_claims(config, curves, failing={"gm": "x"})}
    fails_gm = "LSTM (16) is above GM (14), which fails"
    assert only_gm[fails_gm].verdict == "reproduced"  # GM failing is the claim
    assert rows["GM (14) fails to work well: the dense reward (12) is above it"].verdict == (
        "reproduced"
    )
    assert FAILS_CHECK in VERDICTS


def test_ablation_claims_take_the_scoreboards_rule_and_stay_off_it():
    """The fixed reacher's GM (9) at learning rate 1e-4: "near dense" by the same rule
    (reproduced within the margin, contradicted far below it); the scoreboard's claims
    never include it."""
    config = make_config("reacher_fixed", "smoke")
    (claim,) = config.ablation_claims
    for level, expected in ((0.98, "reproduced"), (0.5, "contradicted")):
        curves = _curves({"dense": 1.0, "gm_env": 0.4, "gm_env_low_lr": level})
        (row,) = check_claims(config, curves, claims=config.ablation_claims)
        assert (row.claim, row.verdict) == (claim.text, expected)
        assert claim.text not in {c.claim for c in check_claims(config, curves)}


def test_claims_skip_missing_variants_and_final_uses_the_last_evaluations():
    config = make_config("mover", "smoke")
    x = np.arange(4)
    curves = {"dense": (x, np.array([[0.0, 0.0, 0.0, 1.0]] * 3))}
    assert check_claims(config, curves) == []
    assert final_scores(curves, 1)["dense"].tolist() == [1.0, 1.0, 1.0]


def test_the_curves_band_is_the_verdicts_t_interval():
    """The band at a point is the 95% t-interval of the seeds' values there, the
    interval the claims and the baseline check read; one seed draws no band."""
    from rse.plots import seed_band
    from rse.stats import seed_interval

    y = np.array([[0.0, 0.1], [0.0, 2.0], [0.3, 0.2]])
    mean, low, high = seed_band(y)
    for j in range(y.shape[1]):
        assert (low[j], high[j]) == pytest.approx(seed_interval(y[:, j]))
    # t at 2 degrees of freedom: 4.30 standard errors each side
    assert high[1] - mean[1] == pytest.approx(4.303 * y[:, 1].std(ddof=1) / np.sqrt(3), rel=1e-3)
    one = seed_band(y[:1])
    assert np.array_equal(one[1], one[2]) and np.array_equal(one[0], y[0])


def test_measured_rate_shares_a_batchs_wall_time_among_its_runs(tmp_path):
    """Two runs of one batch (100 s of wall time, 1000 steps each) and one alone (50 s,
    500 steps): 2500 steps over 50 + 50 + 50 core-seconds; behaviour cloning left out."""
    import json

    from rse.book import measured_rate
    from rse.store import ResultsStore

    store = ResultsStore(tmp_path, "exp", "default", "abcd1234")
    assert measured_rate(store) is None
    runs = {
        "a/seed-0": ({"timesteps": [0, 1000], "batch": 2}, 100.0),
        "b/seed-0": ({"timesteps": [0, 1000], "batch": 2}, 100.0),
        "c/seed-0": ({"timesteps": [0, 500]}, 50.0),
        "bc/seed-0": ({"timesteps": [0, 500], "learner": "behaviour cloning (rse.bc)"}, 9.0),
    }
    for name, (result, wall) in runs.items():
        path = store.path(name)
        path.mkdir(parents=True)
        _write_run(path, result)
        (path / "provenance.json").write_text(json.dumps({"wall_time_s": wall}))
    rate, n = measured_rate(store)
    assert n == 3 and rate == pytest.approx(2500 / 150)
    assert measured_rate(store, "c") == (pytest.approx(500 / 50), 1)  # one reward's runs
    assert measured_rate(store, "bc") is None and measured_rate(store, "d") is None


def test_profile_costs_take_the_idle_benchmarks_rates(tmp_path):
    """An experiment the pipeline benchmark measured is costed at its idle rate (the
    mover's default figure at 100 agent steps/s: its steps over 360,000 s per hour);
    the others fall back to their committed runs (none in an empty results folder)."""
    from rse.book import idle_rates, profile_costs

    rates_file = tmp_path / "rates.json"
    assert idle_rates(rates_file) == {}
    rates_file.write_text('{"mover": {"agent_steps_per_s": 100.0}}')
    assert idle_rates(rates_file) == {"mover": 100.0}
    table = profile_costs(tmp_path, ("default",), rates=idle_rates(rates_file))
    config = make_config("mover", "default")
    steps = config.book_seeds * sum(
        config.agent_steps_of(v.name) for v in config.variants if not v.behaviour_cloning
    )
    mover = next(r for r in table.splitlines() if r.startswith("| mover |"))
    assert f"| {steps:,} | 100 (idle) | {steps / 100 / 3600:.1f} |" in mover
    fixed = next(r for r in table.splitlines() if r.startswith("| reacher_fixed |"))
    assert "not measured" in fixed


def test_wall_time_table_counts_a_batchs_wall_time_once(tmp_path):
    """The runs trained in one batch of 700 s cost 700 s in all, not 700 each."""
    import json

    from rse.report import wall_time_table
    from rse.store import ResultsStore

    config = make_config("mover", "default")
    store = ResultsStore(tmp_path, "mover", "default", config.hash())
    batch = [(v.name, 0) for v in config.variants]
    for name, seed in batch:
        path = store.path(f"{name}/seed-{seed}")
        path.mkdir(parents=True)
        _write_run(path, {"batch": len(batch), "score": [0.0]})
        (path / "provenance.json").write_text(json.dumps({"wall_time_s": 700.0}))
    table = wall_time_table(config, store, [0])
    assert "| **total** | | **700** |" in table
    assert len(batch) > 1
    label = config.variant(batch[0][0]).label  # a curve by its label, not its store name
    assert f"| agents: {label} | 1/1 | {700 / len(batch):,.0f} |" in table


def _store_with_dense(tmp_path, final: list[float], variant: str = "dense"):

    from rse.store import ResultsStore

    config = make_config("mover", "default")
    store = ResultsStore(tmp_path, "mover", "default", config.hash())
    for seed, value in enumerate(final):
        path = store.path(f"{variant}/seed-{seed}")
        path.mkdir(parents=True)
        curve = {"episode": [0, 1, 2, 3, 4], "score": [0.0, 0.2, value, value, value]}
        _write_run(path, curve)
    return config, store


@pytest.mark.parametrize(
    "final, learned", [([0.9, 0.8, 0.85], True), ([0.9, 0.4, 0.6], False), ([0.6] * 3, False)]
)
def test_findings_say_whether_the_baseline_learned_by_its_interval(tmp_path, final, learned):
    """Learned when the t-interval of the baseline's final scores clears the
    config's level (0.7 on the mover): a mean above it with a wide interval does not."""
    from rse.report import findings

    config, store = _store_with_dense(tmp_path, final)
    text = findings(config, store, range(3), [], None)
    assert f"{np.mean(final):.2f}" in text
    assert ("the task is learned at this budget" in text) == learned
    assert ("the task is not learned at this budget" in text) == (not learned)
    assert (
        "100,000 agent steps per curve, 20.0% of the `paper` profile's 500,000 (our guess: "
        "the paper's text does not give it); 3 seeds" in text
    )


@pytest.mark.parametrize("control_final, reward_to_blame", [([0.9] * 3, True), ([0.5] * 3, False)])
def test_findings_tell_a_short_budget_from_a_baseline_reward_by_the_control(
    tmp_path, control_final, reward_to_blame
):
    """The mover's baseline below its level: the control (eq. 18 without the obstacle term,
    maximal at the target) clearing the level blames eq. 18; missing it, the budget."""
    from rse.report import findings

    config, store = _store_with_dense(tmp_path, [0.6] * 3)
    _store_with_dense(tmp_path, control_final, variant=config.control)
    text = findings(config, store, range(3), [], None)
    control = next(line for line in text.splitlines() if line.startswith("- **Control**"))
    assert f"{np.mean(control_final):.2f}" in control and "without the obstacle term" in control
    assert ("the baseline's shortfall is its reward's" in control) == reward_to_blame
    assert ("the budget is too short" in control) == (not reward_to_blame)
    _, learned = _store_with_dense(tmp_path / "learned", [0.9] * 3)  # the baseline learned:
    _store_with_dense(tmp_path / "learned", control_final, variant=config.control)
    assert "**Control**" not in findings(config, learned, range(3), [], None)  # no control


def _mover_check(first: dict[str, bool]):
    """The committed mover store's reward check, each reward of ``first`` kept with its
    ``expert_first`` set as given (the others left out)."""
    import dataclasses
    import json

    from rse.reward_check_rule import RewardCheck

    path = COMMITTED / "mover" / "default-e46d0688" / "checks" / "rewards" / "result.json"
    check = RewardCheck.from_json(json.loads(path.read_text()))
    rows = {k: dataclasses.replace(check.rewards[k], expert_first=v) for k, v in first.items()}
    return dataclasses.replace(check, rewards=rows)


def test_findings_flag_a_claim_on_a_reward_that_failed_its_check(tmp_path):
    from rse.report import findings

    config, store = _store_with_dense(tmp_path, [0.9] * 3)
    claim = ClaimResult(
        claim="LSTM (s') (20) is above dense (18)",
        a="lstm_selected",
        b="dense",
        test="above",
        window="final",
        difference=0.1,
        interval=0.05,
        p_improvement=1.0,
        seeds=3,
        caveats=(),
        verdict="reproduced",
        reason=None,
        holds=True,
    )
    check = _mover_check({"lstm_selected": False, "lstm": True})
    text = findings(config, store, range(3), [claim], check)
    (line,) = [
        x
        for x in text.splitlines()
        if x.startswith("- LSTM (s') (eq. 20) is above dense (eq. 18):")
    ]
    assert "**reproduced** (final scores, A − B = +0.10 ± 0.05)" in line
    assert "LSTM (s') (eq. 20) not clearly paying the held-out expert more" in line
    assert "the reward's result" in line
    ok = findings(config, store, range(3), [claim], _mover_check({"lstm_selected": True}))
    assert "reward's result" not in ok


def test_scoreboard_rows_test_each_claim_or_count_its_missing_runs(tmp_path):
    """The mover's three claims: with only the dense curves stored, each row says how
    many of its runs are done; with both rewards of a claim stored, its verdict."""

    from rse.report import scoreboard_rows

    config, store = _store_with_dense(tmp_path, [0.6, 0.5, 0.55])
    head, *rows = scoreboard_rows(config, store, range(3)).splitlines()
    assert head.startswith("| **§4.2 ")
    assert "(Fig. 5): 3 seeds; agents' budget 20.0% of the `paper` profile's (our guess" in head
    assert len(rows) == len(config.claims) == 3
    assert "pending: 3 of 6 runs done" in rows[0] and "pending: 0 of 6 runs done" in rows[1]
    for seed in range(3):
        path = store.path(f"lstm_selected/seed-{seed}")
        path.mkdir(parents=True)
        curve = {"episode": [0, 1, 2, 3, 4], "score": [0.0, 0.5, 0.9, 0.9, 0.9 + 0.01 * seed]}
        _write_run(path, curve)
    _, *rows = scoreboard_rows(config, store, range(3)).splitlines()
    assert rows[2].startswith("| “The LSTM based prediction method learns to reach")
    cells = [c.strip() for c in rows[2].strip("|").split(" | ")]
    assert cells[0].endswith("(§4.2) *Tested as*: LSTM (s') (eq. 20) is above dense (eq. 18)")
    assert cells[1].startswith('<span class="verdict verdict-') and "final" in cells[2]
    assert cells[4] == "A: the best overall · B: slower than LSTM"
    assert config.claims[2].text.startswith("LSTM (s') (20) is above")  # the key, as it was
    assert "✓ reproduced</span> |" in rows[2] and "final" in rows[2]
    assert "pending: 3 of 6 runs done" in rows[1]  # LSTM (19) still missing


def test_the_tables_typeset_what_the_claims_write_plainly():
    from rse.report.tables import typeset

    assert typeset("GM on τ^2k (9) is above GM on τ^1k (10)") == (
        r"GM on $\tau^{2k}$ (eq. 9) is above GM on $\tau^{1k}$ (eq. 10)"
    )
    quote = 'based on τ^{1k} (§4.1.1), "GM with r_t^{env} " (Fig. 3) in (2019)'
    assert typeset(quote) == (
        r'based on $\tau^{1k}$ (§4.1.1), "GM with $r_t^{env}$ " (Fig. 3) in (2019)'
    )
    # a quote keeps the paper's words: a numbered "(1)" there is not our equation
    assert typeset("steps (1) and (2) of τ^2k", equations=False) == (
        r"steps (1) and (2) of $\tau^{2k}$"
    )


def test_figure_captions_say_profile_seeds_and_commits_in_words():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from rse.plots import provenance_caption

    fig = plt.figure()
    clean, dirty = "a" * 40, "b" * 40 + "-dirty"
    text = provenance_caption(fig, "default", 5, [clean, dirty], "unknown")
    assert (
        text
        == fig.rse_caption
        == (
            f"Profile `default`, 5 seeds, from runs made at commit {'a' * 12}, "
            f"commit {'b' * 12} with uncommitted changes; drawn at an unrecorded commit."
        )
    )
    assert "(no stored run)" in provenance_caption(fig, "smoke", 1, [], clean)
    assert fig.texts == []  # nothing drawn over the axes: the caption is text
    plt.close(fig)


# -- the paper beside us, the figures, numbers in prose, rerun commands -------------------


def test_paper_reference_names_only_curves_the_configs_have():
    """Every experiment has an entry whose figure is its config's, and every curve it
    names is one of the config's (``paper_reference`` raises otherwise)."""
    from rse.configs import CONFIGS
    from rse.report import paper_reference

    for name in CONFIGS:
        config = make_config(name, "default")
        figure, says = paper_reference(config)
        assert figure == config.paper_figure
        assert says and set(says) <= {v.name for v in config.variants}
        assert all(s.says and s.source for s in says.values())
    mario = paper_reference(make_config("mario", "default"))[1]["distance"]
    assert (mario.value_low, mario.value_high, mario.at_steps) == (600, 700, 3_000_000)


@pytest.mark.parametrize(
    "body, words",
    [
        ('figure = "Fig. 5"\nlsmt = { says = "best", source = "§4.2" }', "'lsmt', not a curve"),
        ('figure = "Fig. 9"', "figure = 'Fig. 9'"),
        ('figure = "Fig. 5"\nlstm = { says = "best" }', "needs says and source"),
    ],
)
def test_paper_reference_rejects_a_bad_file_in_one_line_naming_it(tmp_path, body, words):
    from rse.errors import RseInputError
    from rse.report import paper_reference

    path = tmp_path / "ref.toml"
    path.write_text("[mover]\n" + body + "\n")
    with pytest.raises(RseInputError, match=str(path)) as e:
        paper_reference(make_config("mover", "default"), path)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_forest_and_score_figures_show_every_curve_and_what_the_paper_says(tmp_path):
    """The mover with dense and both LSTMs stored: the score figure has one panel per
    estimated reward (2), the forest plot a row per curve with the paper's words."""
    import json

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from rse.report import forest_figure, load_curves, score_figure

    config, store = _store_with_dense(tmp_path, [0.6, 0.5, 0.55])
    for name in ("lstm", "lstm_selected"):
        for seed in range(3):
            path = store.path(f"{name}/seed-{seed}")
            path.mkdir(parents=True)
            curve = {"episode": [0, 1, 2, 3, 4], "score": [0.0, 0.3, 0.7, 0.8, 0.8 + seed / 100]}
            _write_run(path, curve)
    for path in store.dir.glob("*/seed-*"):
        (path / "provenance.json").write_text(json.dumps({"git_commit": "abc"}))
    curves = load_curves(config, store, range(3))
    fig = score_figure(config, store, curves, "default", range(3), "abc", "t")
    titles = [ax.get_title() for ax in fig.axes if ax.axison]
    assert titles == ["LSTM (19)", "LSTM (s') (20)"]
    fig = forest_figure(config, store, curves, "default", range(3), "abc")
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "paper: the best overall" in texts and "paper: slower than LSTM" in texts
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == [
        "Dense (18)",
        "LSTM (19)",
        "LSTM (s') (20)",
    ]
    assert "no figure images" in fig.rse_caption
    plt.close("all")


def test_untied_numbers_flags_budgets_typed_in_prose_but_not_the_papers():
    from rse.book import untied_numbers

    assert untied_numbers("LSTMs train 5 epochs at batch 256.") == [
        "LSTMs train 5 epochs at batch 256."
    ]
    assert untied_numbers("the paper's expert trained for 1000 episodes.") == []
    assert untied_numbers("expert 80 episodes (the paper: 1000 episodes).") == [
        "expert 80 episodes"
    ]
    assert untied_numbers("four 42×42 frames; `agent_steps` steps; §6.4's 2M transitions") == []


def test_no_page_types_a_budget_or_training_size_in_its_prose():
    """Every budget or training size a page's prose states is the paper's (attributed in
    its clause) or comes from code (the config and scale tables, generated findings)."""
    from pathlib import Path

    import jupytext

    from rse.book import page_notebooks, untied_numbers

    root = Path(__file__).resolve().parent.parent / "notebooks"
    typed = {
        path.name: [
            u
            for c in jupytext.read(path).cells
            if c.cell_type == "markdown"
            for u in untied_numbers(c.source)
        ]
        for path in page_notebooks(root)
    }
    assert not any(typed.values()), typed


def test_profile_difference_table_lists_each_departure_with_both_values():
    from rse.report import profile_difference_table

    config = make_config("flappy", "default")
    table = profile_difference_table(config, "default")
    assert "| `agent_steps` | 100,000 | 1,000,000 |" in table
    assert "| `dqn.buffer_size` | 50,000 | 2,000,000 |" in table
    assert "dqn.gamma" not in table  # equal in both
    paper = make_config("flappy", "paper")
    assert "has the `paper` profile's values" in profile_difference_table(paper, "paper")


def test_rerun_commands_are_valid_as_written():
    """The page's commands: ``rse run`` parses with the CLI's own parser, the notebook
    papermill runs exists, and every ``-p`` it passes is a parameter of that notebook."""
    import shlex
    from pathlib import Path

    import jupytext

    from rse.book import rerun_commands
    from rse.cli import _parser
    from rse.configs import CONFIGS, seed_list

    root = Path(__file__).resolve().parent.parent
    for name in CONFIGS:
        text = rerun_commands(name, "paper", [3, 4], notebooks=root / "notebooks")
        lines = text.replace("\\\n", " ").splitlines()
        run = shlex.split(lines[1])
        assert run[:3] == ["python", "-m", "rse"]
        args = _parser().parse_args(run[3:])
        assert (args.experiment, args.profile, args.seeds) == (name, "paper", "3,4")
        one = rerun_commands(name, "paper", [3], notebooks=root / "notebooks").splitlines()[1]
        assert seed_list(_parser().parse_args(shlex.split(one)[3:]).seeds) == [3]
        pm = shlex.split(lines[2])
        assert pm[:4] == ["papermill", "-k", "python3", "--cwd"]
        notebook = root / pm[5]
        assert notebook.exists(), notebook
        cells = jupytext.read(notebook).cells
        source = next(c.source for c in cells if "parameters" in c.metadata.get("tags", []))
        passed = [pm[i + 1] for i, a in enumerate(pm) if a == "-p"]
        assert passed == ["profile", "seeds", "figures_dir"]
        assert all(f"{p} = " in source for p in passed)


def test_seeds_to_decide_inverts_the_t_interval():
    """With the spread of 5 seeds, the answer's interval is just narrow enough for a
    verdict and one seed fewer is not, in whichever direction the mean points ("not
    reproduced" too); a mean on the claim's boundary is never decided."""
    from scipy import stats

    from rse.report import seeds_to_decide

    sd = 0.3
    half = stats.t.ppf(0.975, 4) * sd / np.sqrt(5)

    def width(k):
        return stats.t.ppf(0.975, k - 1) * sd / np.sqrt(k)

    for test, diff, expected in (
        ("above", 0.15, "reproduced"),
        ("above", -0.2, "contradicted"),
        ("above", 0.02, "not reproduced"),  # inside ±0.1 long before it clears 0
        ("near", 0.03, "reproduced"),
        ("at least", -0.05, "reproduced"),
        ("at least", -0.3, "contradicted"),
    ):
        k, v = seeds_to_decide(test, diff, half, 5)
        assert v == expected, (test, diff, v)
        assert verdict(test, diff - width(k), diff + width(k)) == expected
        assert verdict(test, diff - width(k - 1), diff + width(k - 1)) == "inconclusive"
    assert seeds_to_decide("near", NEAR, half, 5) is None
    assert seeds_to_decide("above", 0.1, 0.0, 5) is None  # no spread to go on
    with pytest.raises(ValueError, match="unknown claim test"):
        seeds_to_decide("below", 0.1, half, 5)


def test_the_injected_parameters_lose_their_source_and_no_other_cell_does(tmp_path):
    import json

    from rse.book import remove_injected_parameters

    path = tmp_path / "page.ipynb"
    cells = [
        {"cell_type": "code", "metadata": {"tags": ["parameters", "remove-input"]}, "source": "a"},
        {"cell_type": "code", "metadata": {"tags": ["injected-parameters"]}, "source": "b"},
        {"cell_type": "code", "metadata": {"tags": ["hide-input"]}, "source": "c"},
    ]
    path.write_text(json.dumps({"cells": cells, "metadata": {}, "nbformat": 4}))
    remove_injected_parameters(path)
    tags = [c["metadata"].get("tags", []) for c in json.loads(path.read_text())["cells"]]
    assert tags == [
        ["parameters", "remove-input"],
        ["injected-parameters", "remove-input"],
        ["hide-input"],
    ]


def test_a_page_opens_with_its_scoreboard_rows_then_what_they_were_drawn_from(tmp_path):
    """No set-up code or printed line comes first: the rows, then the profile, seeds,
    store (relative to the repository) and commit."""
    from rse.pages import Page

    page = Page.open("mover", "smoke", 2, tmp_path / "results", tmp_path / "figures")
    text = page.opening("paper")
    assert text.startswith("| the paper's sentence")
    line = text[text.index("**This experiment's rows") :].split("\n")[0]
    assert "profile `smoke`, seeds [0, 1], store `" in line and "commit `" in line
    for name in sorted(Path("notebooks").glob("0*.py")):
        head = name.read_text().split("page.opening(")[0]
        assert "hide-input" not in head, f"{name}: a set-up cell shows a code bar"


def test_a_page_drawn_without_training_trains_nothing(tmp_path, monkeypatch):
    """``RSE_TRAIN=0`` (``make pages``): ``Page.train``, ``Page.state_models`` and
    ``Page.reward_check`` leave an empty store empty and give no curves, no model and no
    check (a state model added after a committed store is not fitted into it), so the
    page draws what is there."""
    from rse.pages import Page
    from rse.report import loss_figure

    monkeypatch.setenv("RSE_TRAIN", "0")
    page = Page.open("reacher_fixed", "smoke", 1, tmp_path / "results", tmp_path / "figures")
    assert page.train() == {}
    assert page.state_models(demos=None) == {}  # nothing to fit: the demos are not read
    fig, drawn = loss_figure(page.config, page.store)
    assert not fig.axes[0].lines and drawn == []  # none stored
    assert page.reward_check(expert=None) is None
    assert "not in the store yet" in page.reward_check_table(None)
    assert not (tmp_path / "results").exists()


def test_budget_to_level_extrapolates_a_rising_curve_and_not_a_flat_one():
    """A baseline rising by 0.1 per 100 episodes at the end, at 0.5 after 400, would reach
    0.7 at about 600; one that is flat over its second half would not reach it."""
    from rse.report import budget_to_level, late_trend

    x = np.arange(0, 401, 20.0)
    rng = np.random.default_rng(0)
    rising = 0.1 + 0.001 * x + rng.normal(0, 0.002, (5, len(x)))
    slope, half = late_trend(x, rising)
    assert slope == pytest.approx(0.001, rel=0.05) and 0 < half < 2e-4
    trend, reach = budget_to_level(x, rising, 0.7)
    assert trend == "rising" and reach == pytest.approx(600, rel=0.03)
    flat = np.minimum(0.5, 0.005 * x) + rng.normal(0, 0.02, (5, len(x)))
    assert budget_to_level(x, flat, 0.7) == ("flat", None)
    assert budget_to_level(x, 1 - 0.001 * x + 0 * rising, 0.7) == ("falling", None)


def test_findings_say_whether_a_longer_budget_would_lift_the_baseline(tmp_path):

    from rse.report import findings
    from rse.store import ResultsStore

    config = make_config("mover", "default")
    store = ResultsStore(tmp_path, "mover", "default", config.hash())
    for seed in range(3):
        path = store.path(f"dense/seed-{seed}")
        path.mkdir(parents=True)
        episode = list(range(0, 101, 10))
        score = [0.005 * e + 0.01 * seed for e in episode]  # 0.5 at 100 episodes, rising
        _write_run(path, {"episode": episode, "score": score})
    text = findings(config, store, range(3), [], None)
    assert "It still rises over the second half of its budget (+0.25 ± 0.00" in text
    assert "would reach 0.7 at about 138 episodes (1.4× this budget)" in text  # 0.51 at 100
    wide = make_config("mover", "default")
    store = ResultsStore(tmp_path / "wide", "mover", "default", wide.hash())
    for seed, top in enumerate((0.95, 0.6, 0.9)):  # mean line ends above 0.7, seeds spread
        path = store.path(f"dense/seed-{seed}")
        path.mkdir(parents=True)
        score = [top * e / 100 for e in episode]
        _write_run(path, {"episode": episode, "score": score})
    text = findings(wide, store, range(3), [], None)
    assert "not clearly at or above 0.7" in text
    assert "the seeds' mean line already ends at or above 0.7" in text and "× this" not in text
    flat = ResultsStore(tmp_path / "flat", "mover", "default", wide.hash())
    for seed, wobble in enumerate((0.02, -0.03, 0.01)):  # at 0.5 from episode 50 on
        path = flat.path(f"dense/seed-{seed}")
        path.mkdir(parents=True)
        score = [min(0.5, 0.01 * e) + (wobble if e % 20 else -wobble) for e in episode]
        _write_run(path, {"episode": episode, "score": score})
    text = findings(wide, flat, range(3), [], None)
    assert "It does not clearly rise over the second half of its budget" in text
    assert "do not show that a longer budget would lift it" in text and "× this" not in text
    falling = ResultsStore(tmp_path / "falling", "mover", "default", wide.hash())
    for seed in range(3):
        path = falling.path(f"dense/seed-{seed}")
        path.mkdir(parents=True)
        score = [0.6 - 0.003 * e + 0.01 * seed for e in episode]
        _write_run(path, {"episode": episode, "score": score})
    text = findings(wide, falling, range(3), [], None)
    assert "It falls over the second half of its budget (-0.15 ± 0.00" in text
    assert "a longer budget alone would not lift it" in text


def test_tables_of_a_store_with_missing_runs_say_what_is_pending(tmp_path):
    """Mario with only two of five curiosity seeds: the episode table has a pending row
    for each reward, with its count, and a page with no tested claim says so."""

    from rse.report import claims_table, episode_table, findings
    from rse.store import ResultsStore

    config = make_config("mario", "default")
    store = ResultsStore(tmp_path, "mario", "default", config.hash())
    for seed in range(2):
        path = store.path(f"curiosity/seed-{seed}")
        path.mkdir(parents=True)
        _write_run(path, {"score": [0.0]})
    rows = episode_table(config, store, range(5)).splitlines()[2:]
    assert len(rows) == len(config.variants)
    assert "| Curiosity (26) | pending: 2 of 5 runs done |" in "\n".join(rows)
    assert "pending: 0 of 5 runs done" in rows[0]
    assert claims_table([]).startswith("*No claim has all its runs")
    text = findings(config, store, range(5), [], None)
    assert (
        "- 3D-CNN (eq. 28) learns faster than curiosity (eq. 26): pending (2 of 10 runs done)."
        in text
    )
    stays = "naïve (eq. 27) stays at the start: most late episodes never pass x = 100"
    assert f"{stays}: pending (0 of 5 runs done)." in text
    untested = "- The distance reward (eq. 24) does not reach large distances: **not tested**"
    assert f"{untested}: the paper's runs" in text


def test_the_tally_counts_each_verdict_with_its_badge():
    """The book's first line: every claim counted once by its verdict, pending ones
    too, each level with the badge the scoreboard uses."""
    from rse.book import tally
    from rse.report.tables import verdict_badge

    line = tally(["reproduced", "inconclusive", "inconclusive", "pending", "contradicted"])
    assert line.startswith("**5 claims:**")
    unit = '<span class="tally-item">{} <b>{}</b></span>'  # a badge and its count, unbroken
    assert unit.format(verdict_badge("inconclusive"), 2) in line
    assert unit.format(verdict_badge("reproduced"), 1) in line
    assert unit.format("pending", 1) in line
    assert "not reproduced" not in line  # a level no claim got is left out
    assert "↯ contradicted" in verdict_badge("contradicted")  # a mark beside the colour


def test_the_built_books_check_finds_machine_paths_and_tables_left_as_text(tmp_path):
    """``make pages`` fails on a page that shows a machine's path or a markdown table
    row that was not rendered (a row cut off from its table's header)."""
    from rse.book import html_defects
    from rse.store import REPO_ROOT

    good = "<html><body><table><tr><td>lstm</td><td>0.7</td></tr></table>"
    good += "<p>store data/results/mover</p><script>var a = '| x |';</script></body></html>"
    (tmp_path / "good.html").write_text(good)
    assert html_defects(tmp_path) == []
    (tmp_path / "bad.html").write_text(
        f"<p>store {REPO_ROOT}/data/results</p><p>\n| lstm | residual | 0.69 |\n</p>"
    )
    found = html_defects(tmp_path)
    assert len(found) == 2 and all(d.startswith("bad.html: ") for d in found)
    assert "machine's path" in found[0] and "left as text" in found[1]
    (tmp_path / "bad.html").unlink()  # another machine's checkout, in a warning's text
    (tmp_path / "other.html").write_text(
        "<pre>/check/elsewhere/.venv/lib/python3.11/site-packages/gym/box.py:297: "
        "UserWarning</pre><p>papermill … /tmp/03_obstacle-paper.ipynb</p>"
    )
    (other,) = html_defects(tmp_path)
    assert other.startswith("other.html: shows the machine's path /check/elsewhere/.venv")


def test_a_saved_figure_records_its_smallest_font_and_dpi_for_the_book_check(tmp_path):
    """``Page.save`` writes the figure's smallest font (a legend at 6 pt, below the tick
    labels' 10) and its dpi into the PNG, and the book check reads back those numbers."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from rse.book_check import png_font_record
    from rse.pages import FIGURE_DPI, Page
    from rse.plots import smallest_font_pt

    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1], label="a curve")
    ax.legend(fontsize=6)
    ax.set_title("")  # an empty text is not a font the reader sees
    assert smallest_font_pt(fig) == 6
    fig.rse_caption = "profile smoke, 1 seed"
    page = Page.__new__(Page)
    page.figures = tmp_path
    page.save(fig, "a.png")
    assert png_font_record((tmp_path / "a.png").read_bytes()) == (6.0, float(FIGURE_DPI))
    empty = plt.figure()
    assert smallest_font_pt(empty) is None
    plt.close("all")


def test_figure_defects_find_run_together_ticks_and_labels_in_another_panel():
    """Fig. 7's old x ticks (50000100000150000) and Fig. 8's old right label are found; a
    figure drawn with room is not flagged; and a page refuses to save a flagged one."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from rse.pages import Page
    from rse.plots import figure_defects

    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 150_000], [0, 1])
    ax.set_xticks([0, 50_000, 100_000, 150_000])
    assert any("'50000' and '100000' overlap" in d for d in figure_defects(fig))
    page = Page.__new__(Page)
    with pytest.raises(ValueError, match="figure crowded.png: panel 0: x tick labels"):
        page.save(fig, "crowded.png")
    fig, (left, right) = plt.subplots(1, 2, figsize=(4, 2))
    left.plot([0, 1])
    right.plot([0, 1])
    right.set_ylabel("normalized score", labelpad=40)
    assert figure_defects(fig) == ["panel 1: label 'normalized score' runs into panel 0"]
    right.set_ylabel("normalized score", labelpad=4)
    fig.set_size_inches(8, 3)
    fig.tight_layout()
    assert figure_defects(fig) == []
    plt.close("all")


def test_a_pages_cost_and_the_books_are_the_cost_tables():
    """The core-hours a page states beside its commands and the book's total are those
    of the cost table's rows (one computation, :func:`rse.book.agent_core_hours`)."""
    from pathlib import Path

    from rse.book import agent_core_hours, book_cost_sentence, profile_costs

    rates = {"mover": 100.0}
    rate, hours = agent_core_hours("mover", "paper", Path("/nonexistent"), rates)
    row = next(
        r
        for r in profile_costs(Path("/nonexistent"), ("paper",), rates).splitlines()
        if r.startswith("| mover |")
    )
    assert rate == "100 (idle)" and f"| {rate} | {hours:.1f} |" in row
    assert agent_core_hours("flappy", "paper", Path("/nonexistent"), rates) == (
        "not measured",
        None,
    )
    from rse.configs import CONFIGS

    total = sum(agent_core_hours(n, "default", Path("/nonexistent"))[1] or 0 for n in CONFIGS)
    assert f"about {total:,.0f} core-hours" in book_cost_sentence(Path("/nonexistent"))
    # and what the stores spent before the agents: their steps' recorded wall times
    from rse import pipeline
    from rse.book import preparation_core_hours
    from rse.configs import make_config
    from rse.store_layout import EXPERT

    assert preparation_core_hours(Path("/nonexistent")) == 0.0
    committed = preparation_core_hours(pipeline.DEFAULT_RESULTS)
    expert_s = sum(
        pipeline.store_for(
            make_config(n, "default"), "default", pipeline.DEFAULT_RESULTS
        ).provenance(EXPERT)["wall_time_s"]
        for n in CONFIGS
    )
    assert committed > expert_s / 3600
    assert f"took {committed:,.0f} core-hours more" in book_cost_sentence(pipeline.DEFAULT_RESULTS)


PAPER_TEXT = Path(__file__).resolve().parents[2] / "shared" / "paper"


def _squash(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.skipif(not PAPER_TEXT.is_dir(), reason="the paper's text is not beside the checkout")
def test_every_claim_quotes_the_paper_verbatim():
    """Each claim's `quote` is a sentence of the paper as printed (whitespace aside), in
    the section its `source` names; the three §4.1.2 sentences the audit found untested
    (LSTM best, every estimated reward above sparse) and §4.1.1's faster convergence have
    their rows."""
    from rse.configs import CONFIGS

    paper = _squash(" ".join(p.read_text() for p in PAPER_TEXT.glob("*.txt")))
    for experiment in CONFIGS:
        config = make_config(experiment, "default")
        for c in config.claims + config.ablation_claims:
            assert _squash(c.quote) in paper, (experiment, c.text)
            assert c.source == f"§{config.section}", (experiment, c.text)
    rows = {(c.a, c.b, c.window) for c in make_config("reacher_random", "default").claims}
    assert {("lstm_residual", "ns", "final")} | {
        (x, "sparse", "final") for x in ("gm", "ns", "lstm_residual", "fm")
    } <= rows
    rows = {(c.a, c.b, c.window) for c in make_config("reacher_fixed", "default").claims}
    assert {("gm_env", "dense", "early"), ("gm_env", "sparse", "early")} <= rows


def test_a_claim_validates_itself():
    from rse.configs import Claim

    with pytest.raises(ValueError, match="quote the paper"):
        Claim("A above B", "a", "b", "above", "final")
    with pytest.raises(ValueError, match="says why"):
        Claim("A above B", "a", "b", "untested", "final", quote="q", source="§1")
    with pytest.raises(ValueError, match="B is None"):
        Claim("A stays", "a", "b", "stays", "late", quote="q", source="§1")


def test_a_claim_on_agents_that_learned_nothing_is_not_testable():
    """The rule (of 2026-12-25): "above" is not testable only where A and B are both
    shown at a random policy's level (each interval within the margin of 0); "near"
    needs its reference at the learned level. There the verdict is "not testable", with
    the reason; elsewhere the usual verdict."""
    config = make_config("reacher_random", "smoke")
    by = lambda claims: {(c.a, c.b, c.window): c for c in claims}  # noqa: E731
    # both at a random policy's level: GM above sparse is not testable, whatever the gap
    curves = _curves(
        {"gm": 0.05, "sparse": -0.04, "lstm_residual": 0.9, "dense": 0.95, "ns": 0.5, "fm": 0.2}
    )
    got = by(check_claims(config, curves))
    gm = got[("gm", "sparse", "final")]
    assert gm.verdict == "not testable" and "both at a random policy's level" in gm.reason
    assert gm.difference > 0.05  # the gap alone would have said "reproduced"
    assert got[("lstm_residual", "sparse", "final")].verdict == "reproduced"  # A learned
    assert got[("lstm_residual", "dense", "final")].verdict == "reproduced"  # dense's level
    assert got[("lstm_residual", "sparse", "final")].reason is None
    # one of them below random play by more than the margin: not at its level, tested
    below = _curves(
        {"gm": -0.05, "sparse": -0.3, "lstm_residual": 0.9, "dense": 0.95, "ns": 0.5, "fm": 0.2}
    )
    assert by(check_claims(config, below))[("gm", "sparse", "final")].verdict == "reproduced"
    # the reference of a "near" claim below its learned level (0.7): not testable
    low = _curves(
        {"lstm_residual": 0.3, "dense": 0.35, "sparse": 0.0, "gm": 0.0, "ns": 0.3, "fm": 0.1}
    )
    near = by(check_claims(config, low))[("lstm_residual", "dense", "final")]
    assert near.verdict == "not testable" and "learned level 0.7" in near.reason
    assert "not testable" in VERDICTS


def test_a_stays_claim_reads_the_agents_own_late_episodes(tmp_path):
    """Mario's naïve 3D-CNN "converged to a solution of remaining fixed at the initial
    state": reproduced where most of each seed's late training episodes never pass
    `stuck_below`, contradicted where most do; episodes of the first two thirds do not
    count."""
    from rse.report.claims import late_stuck_shares
    from rse.store import ResultsStore

    config = make_config("mario", "smoke")
    steps = config.agent_steps_of("cnn3d_naive")
    verdicts, reasons = {}, {}
    cases = (("stuck", 60, 60), ("moving", 400, 60), ("no floor", 60, 400))
    for name, late_x, zero_x in cases:
        store = ResultsStore(tmp_path / name, "mario", "smoke", config.hash())
        for variant, at in (("cnn3d_naive", late_x), ("zero", zero_x)):
            for seed in range(4):
                path = store.path(f"{variant}/seed-{seed}")
                path.mkdir(parents=True)
                # early episodes go far, late ones (past 2/3 of the budget) stay at `at`
                t = [steps * f for f in (0.1, 0.3, 0.5, 0.7, 0.8, 0.9, 1.0)]
                x = [900, 800, 700, at, at, at + seed, 900 if seed == 0 else at]
                run = {"episode_timesteps": t, "episode_values": x, "episode_lengths": [50] * 7}
                _write_run(path, {**run, "score": [0.0] * 7})
        shares = late_stuck_shares(config, store, range(4))
        (c,) = [c for c in check_claims(config, {}, shares) if c.test == "stays"]
        verdicts[name], reasons[name] = c.verdict, c.reason
    # the floor (rule of 2026-12-25): where not even the zero reward's agents stay, an
    # agent that stays or not says nothing of the naive reward
    assert verdicts == {"stuck": "reproduced", "moving": "contradicted", "no floor": "not testable"}
    assert "not even the zero reward's agents stay" in reasons["no floor"]


def test_probability_of_improvement_counts_seed_pairs_and_ties_half():
    from rse.stats import probability_of_improvement

    assert probability_of_improvement([3.0, 4.0], [1.0, 2.0]) == 1.0
    assert probability_of_improvement([1.0, 2.0], [3.0, 4.0]) == 0.0
    # pairs (1,1) tie, (1,3) lose, (5,1) win, (5,3) win: (0.5 + 0 + 1 + 1) / 4
    assert probability_of_improvement([1.0, 5.0], [1.0, 3.0]) == 0.625
    a, b = np.random.default_rng(0).normal(size=(2, 7))
    assert probability_of_improvement(a, b) + probability_of_improvement(b, a) == 1.0


def test_the_later_methods_table_sets_each_method_against_the_papers_reward(tmp_path):
    """On the mover: LSTM (s') at 0.8, GAIfO at 0.3, dense at 0.8 (3 seeds each, a little
    spread), BCO missing. LSTM (s') is above GAIfO (P = 1), neither is above against
    dense, BCO's row is pending with its count; the table prints all of it."""
    from rse.report.later_methods import later_rows, later_table

    for variant, level in (("lstm_selected", 0.8), ("gaifo", 0.3), ("dense", 0.8)):
        config, store = _store_with_dense(
            tmp_path, [level + d for d in (-0.02, 0.0, 0.03)], variant
        )
    rows = {r["method"]: r for r in later_rows(config, store, range(3))}
    assert list(rows) == ["lstm_selected", "gaifo", "bco", "dense"]
    assert rows["gaifo"]["above"] == "LSTM (s') (20)" and rows["gaifo"]["p_improvement"] == 1.0
    assert rows["gaifo"]["difference"] == pytest.approx(0.5)
    assert rows["dense"]["above"] == "neither"
    assert rows["bco"]["pending"] == "0 of 3 runs done"
    table = later_table(config, store, range(3))
    assert "| mover avoiding an obstacle | GAIfO | 0.30 (" in table
    assert "+0.50 (" in table and "pending: 0 of 3 runs done" in table


def test_caveats_say_what_decides_how_to_read_a_verdict():
    """Dense at 0.5 on the mover: every "above" claim has "baseline not learned"; all at
    0.1: a floor on each claim; on the random reacher dense at 1.3: "expert below the
    baseline" on the claims involving dense, not on the others."""
    mover = make_config("mover", "smoke")
    curves = _curves({"dense": 0.5, "lstm": 0.6, "lstm_selected": 0.9})
    for c in check_claims(mover, curves):
        said = "baseline not learned (final score: the interval's lower end 0.4"
        assert any(x.startswith(said) for x in c.caveats), c
        assert not any("floor" in x for x in c.caveats)
    low = _curves({"dense": 0.1, "lstm": 0.1, "lstm_selected": 0.15})
    assert all("floor: A and B below 0.2" in c.caveats for c in check_claims(mover, low))
    reacher = make_config("reacher_random", "smoke")
    names = {v.name for v in reacher.variants}
    by = {
        c.claim: c for c in check_claims(reacher, _curves({n: 0.8 for n in names} | {"dense": 1.3}))
    }
    for claim in reacher.claims:
        if claim.text not in by:
            continue
        flagged = any(x.startswith("expert below the baseline") for x in by[claim.text].caveats)
        assert flagged == ("dense" in (claim.a, claim.b))


def _planned_store(tmp_path):
    """The mover's three claims on hand-made runs, 5 seeds, every curve flat at its
    seed's value, each variant with its own cost per run (provenance wall time)."""
    import json

    from rse.store import ResultsStore

    config = make_config("mover", "default")
    store = ResultsStore(tmp_path, "mover", "default", config.hash())
    dense = np.array([0.5, 0.6, 0.4, 0.55, 0.45])
    values = {
        "dense": (dense, 360.0),
        "lstm": (dense + [0.0, 0.1, -0.1, 0.05, -0.05], 3600.0),
        "lstm_selected": (dense + [0.15, 0.0, 0.2, -0.05, 0.1], 7200.0),
    }
    for variant, (finals, seconds) in values.items():
        for seed, value in enumerate(finals):
            path = store.path(f"{variant}/seed-{seed}")
            path.mkdir(parents=True)
            (path / "result.json").write_text(
                json.dumps({"episode": list(range(6)), "score": [float(value)] * 6})
            )
            (path / "provenance.json").write_text(
                json.dumps({"git_commit": "test", "wall_time_s": seconds})
            )
    return config, store


def test_the_seed_plan_extends_the_cheapest_decidable_claims_within_its_budget(tmp_path):
    """Every inconclusive claim is listed with the seeds that would decide it (those of
    seeds_to_decide); with room for all, each variant gets the most seeds its claims
    need and the cost is the runs added at each variant's own rate, a variant shared by
    two claims counted once; with room for the cheapest only, it alone is planned and
    the others say they are over the budget; a plan is written once."""
    import json

    from rse.errors import RseInputError
    from rse.report import claims_on_store, seeds_to_decide
    from rse.report.plan import seed_plan, write_plan

    config, store = _planned_store(tmp_path / "store")
    tested = {c.claim: c for c in claims_on_store(config, store, range(5))}
    plan = seed_plan(config, store, range(5), budget_core_h=1e6)
    rows = {r["claim"]: r for r in plan["claims"]}
    assert set(rows) == {t for t, c in tested.items() if c.verdict == "inconclusive"}
    assert len(rows) >= 2
    for text, r in rows.items():
        c = tested[text]
        want = seeds_to_decide(c.test, c.difference, c.interval, 5, config.near_margin)
        assert r["seeds_to_decide"] == (want and want[0])
    planned = [r for r in rows.values() if r["planned_seeds"] is not None]
    assert planned and all(r["seeds_to_decide"] <= 20 for r in planned)
    rate = {"dense": 360.0, "lstm": 3600.0, "lstm_selected": 7200.0}
    want_seeds: dict[str, int] = {}
    for r in planned:
        for v in (r["a"], r["b"]):
            want_seeds[v] = max(want_seeds.get(v, 5), r["planned_seeds"])
    assert plan["variants"] == want_seeds
    cost = sum((k - 5) * rate[v] / 3600 for v, k in want_seeds.items())
    assert plan["cost_core_h"] == pytest.approx(cost)
    assert sum(r["cost_core_h"] for r in planned) == pytest.approx(cost)
    assert all(
        r["expected_half_width"] < (r["pilot"]["high"] - r["pilot"]["low"]) / 2 for r in planned
    )

    cheapest = min(planned, key=lambda r: r["cost_core_h"])
    tight = seed_plan(config, store, range(5), budget_core_h=cheapest["cost_core_h"] + 1e-9)
    chosen = [r["claim"] for r in tight["claims"] if r["planned_seeds"] is not None]
    assert chosen == [cheapest["claim"]]
    others = [
        r for r in tight["claims"] if r["claim"] != cheapest["claim"] and r["seeds_to_decide"]
    ]
    assert all(
        r["why_not"].startswith("over the budget") for r in others if r["seeds_to_decide"] <= 20
    )

    assert _planned_runs(plan) == {v: list(range(5, k)) for v, k in want_seeds.items()}

    path = write_plan(plan, tmp_path / "plans")
    assert json.loads(path.read_text())["variants"] == want_seeds
    with pytest.raises(RseInputError, match="written once"):
        write_plan(plan, tmp_path / "plans")


def _planned_runs(plan) -> dict[str, list[int]]:
    """variant → the seeds a plan's commands train, as `rse run`'s parser reads them."""
    from rse.cli import _parser
    from rse.configs import seed_list

    out = {}
    for command in plan["commands"]:
        assert command.split()[:3] == ["python", "-m", "rse"]
        args = _parser().parse_args(command.split()[3:])
        assert args.experiment == plan["experiment"]
        out[args.rewards] = seed_list(args.seeds)
    return out


PLANS = sorted((Path(__file__).resolve().parent.parent / "data" / "plans").glob("*.json"))


@pytest.mark.parametrize("path", PLANS, ids=lambda p: p.stem)
def test_a_committed_plans_commands_train_its_planned_seeds(path):
    """Each command of a committed plan trains its variant's seeds after the pilot's up
    to the planned count, no more and no fewer (a one-seed list keeps its comma)."""
    import json

    plan = json.loads(path.read_text())
    first = len(plan["pilot_seeds"])
    assert _planned_runs(plan) == {v: list(range(first, k)) for v, k in plan["variants"].items()}


def test_one_seed_is_written_as_a_list_not_a_count():
    from rse.configs import seed_list, seeds_text

    for seeds in ([5], [3, 4, 5], range(5, 6)):
        assert seed_list(seeds_text(seeds)) == list(seeds)


def test_a_planned_claim_is_judged_at_its_planned_seeds_once_they_are_in(tmp_path):
    """Before the planned seeds are stored, the pilot's verdict stands with how many
    planned runs are in (and the scoreboard says so); once they are, the claim is taken
    at the planned count, the others stay at the pilot's (the plan's outcome too, with
    the core-hours of the runs it added); a plan of another store is an error."""
    import json

    from rse.errors import RseInputError
    from rse.report.plan import claims_as_planned, plan_outcomes, seed_plan
    from rse.report.tables import scoreboard_rows

    config, store = _planned_store(tmp_path)
    plan = seed_plan(config, store, range(5), budget_core_h=1e6)
    (row,) = [r for r in plan["claims"] if r["planned_seeds"]]
    k = row["planned_seeds"]
    before = {c.claim: c for c in claims_as_planned(config, store, range(5), plan)}
    assert before[row["claim"]].planned_pending == f"planned {k} seeds: 10 of {2 * k} runs in"
    outcome = {r["claim"]: r for r in plan_outcomes(config, store, plan)}
    assert outcome[row["claim"]]["now"].planned_pending is not None
    assert all(r["spent_core_h"] == 0 for r in outcome.values())
    assert before[row["claim"]].seeds == 5
    assert "(the pilot's; planned" in scoreboard_rows(config, store, range(5), plan)
    for variant, level in ((row["a"], 0.7), (row["b"], 0.5)):
        for seed in range(5, k):
            path = store.path(f"{variant}/seed-{seed}")
            path.mkdir(parents=True)
            value = level + 0.01 * (seed % 3)
            (path / "result.json").write_text(
                json.dumps({"episode": list(range(6)), "score": [value] * 6})
            )
            (path / "provenance.json").write_text(json.dumps({"git_commit": "t", "wall_time_s": 1}))
    after = {c.claim: c for c in claims_as_planned(config, store, range(5), plan)}
    assert after[row["claim"]].planned == k and after[row["claim"]].seeds == k
    # the plan's outcome: the claim as the scoreboard takes it, and the added runs' cost
    outcome = {r["claim"]: r for r in plan_outcomes(config, store, plan)}
    assert outcome[row["claim"]]["now"] == after[row["claim"]]
    assert outcome[row["claim"]]["spent_core_h"] == pytest.approx(2 * (k - 5) / 3600)
    assert all(r["spent_core_h"] == 0 for t, r in outcome.items() if t != row["claim"])
    # the page's findings give the pilot's verdict and then the plan's, as the scoreboard
    from rse.report import claims_on_store, findings

    pilot = claims_on_store(config, store, range(5))
    text = findings(config, store, range(5), pilot, None, list(after.values()))
    (line,) = [x for x in text.splitlines() if "took it to" in x]
    assert f"took it to {k} seeds" in line and f"**{after[row['claim']].verdict}**" in line
    assert "took it to" not in findings(config, store, range(5), pilot, None)
    others = [t for t in after if t != row["claim"]]
    assert all(after[t].seeds == 5 and after[t].planned is None for t in others)
    # a claim re-pointed to other variants since the plan is not the plan's to extend
    moved = plan | {"claims": [r | {"b": "elsewhere"} for r in plan["claims"]]}
    repointed = {c.claim: c for c in claims_as_planned(config, store, range(5), moved)}
    assert repointed[row["claim"]].seeds == 5 and repointed[row["claim"]].planned is None
    assert all(r["now"] is None for r in plan_outcomes(config, store, moved))
    with pytest.raises(RseInputError, match="is for store"):
        claims_as_planned(config, store, range(5), plan | {"store": "default-00000000"})


def test_the_book_gives_every_committed_plans_claims_and_what_they_cost():
    """The rerun page's seed-plan table: a row per committed plan (its commit
    and cost) and one per claim of it, none left out, and a claim whose planned runs are
    all in gets its verdict at the planned count, not "pending"."""
    import json
    import re

    from rse.book import seed_plans
    from rse.configs import make_config
    from rse.report.tables import typeset

    text = seed_plans(PLANS[0].parents[1] / "results")
    for path in PLANS:
        plan = json.loads(path.read_text())
        assert f"plan of `{plan['planned_at_commit'][:7]}`" in text, path.name
        config = make_config(plan["experiment"], "default")
        now = {(c.text, c.a, c.b) for c in config.claims}
        for r in plan["claims"]:
            (row,) = [x for x in text.splitlines() if x.startswith(f"| {typeset(r['claim'])} |")]
            if (r["claim"], r["a"], r["b"]) not in now:  # re-pointed since the plan
                assert "re-pointed since the plan" in row, row
            elif r["planned_seeds"] is None:
                assert "not extended" in row and "(the pilot's)" in row, row
            elif "pending" in row:  # some of its planned runs are still to train
                done, total = map(int, re.search(r"(\d+) of (\d+) runs in", row).groups())
                assert done < total, row
            else:
                assert 'class="verdict' in row and "runs in" not in row, row


def test_the_later_methods_description_states_the_runs_settings():
    """No page types GAIfO's or BCO's settings: they come from the config's."""
    import dataclasses

    from rse.configs import make_config
    from rse.lfo import LfOSettings
    from rse.report.later_methods import methods_description

    config = make_config("mover", "smoke")
    text = methods_description(config)
    assert "α = 0.1" in text and "50% of the budget" in text and "λ = 10" in text
    other = dataclasses.replace(config, lfo=LfOSettings(bco_alpha=0.25, bco_pre_share=0.4))
    text = methods_description(other)
    assert "α = 0.25" in text and "40% of the budget" in text


def test_the_final_loss_table_says_when_eval_mode_is_far_from_dropouts_draws():
    """A model with dropout whose eval-mode loss is far above its loss with dropout on
    gets the sentence that says so; within the gap, the other; without dropout, none."""
    from rse.report import final_loss_table

    text = final_loss_table({"lstm": (1e-4, 5e-2, 5e-5), "gm": (1e-5, 2e-5, None)})
    assert "| `gm` | 1e-05 | 2e-05 | 2.00 | — |" in text
    assert "`lstm`'s loss in eval mode (the reward's) is 1000× its loss with dropout on" in text
    assert "`gm`'s" not in text
    assert "within 2× its" in final_loss_table({"lstm": (1e-4, 1e-4, 9e-5)})


def test_the_final_loss_table_and_an_ablation_say_when_a_fit_ended_on_a_noisy_iterate():
    """A model whose final weights are far above its last epoch's loss gets the sentence
    that says so; an ablation comparing it says the comparison is not of the fits, one
    comparing fits within the gap says it is; a model not stored is left out."""
    from rse.report import final_loss_table, iterate_comparison
    from rse.report.tables import ITERATE_GAP

    losses = {"gm": (2e-5, 5.4e-5, None), "gm_low": (4e-6, 8e-5, None)}
    table = final_loss_table(losses)
    assert "`gm_low` ended at 20× its last epoch's loss" in table
    assert "`gm` ended" not in table
    text = iterate_comparison(losses, ["gm", "gm_low", "absent"])
    assert "`gm` 2.7×; `gm_low` 20.0×" in text and "absent" not in text
    assert "does not tell the fits' settings apart" in text
    near = {"gm": (2e-5, 5.4e-5, None), "gm_low": (4e-6, 4e-6 * ITERATE_GAP * 0.9, None)}
    assert "the comparison is of the fits" in iterate_comparison(near, ["gm", "gm_low"])
    assert iterate_comparison(losses, ["absent"]) == ""


def test_tables_name_state_models_by_their_rewards_not_their_store_names():
    """A state model is shown by the labels of the paper's curves that read it (an
    ablation's only where no paper curve does), each once; a kind by the book's name
    (3D-CNN, not CNN3D); with those names the final-loss table and the ablation's
    sentence print no store name."""
    from rse.configs.base import kind_name
    from rse.report import final_loss_table, iterate_comparison

    fixed = make_config("reacher_fixed", "default")
    assert fixed.model_label("gm_2k") == "GM (8), GM with $r^{env}$ (9)"
    assert "learning rate" in fixed.model_label("gm_2k_low_lr")
    assert make_config("mover", "default").model_label("lstm") == "LSTM (19)"
    assert kind_name("cnn3d") == "3D-CNN" and kind_name("cnn_lstm") == "CNN-LSTM"
    names = {m.name: fixed.model_label(m.name) for m in fixed.state_models}
    losses = {"gm_2k": (2e-5, 5.4e-5, None), "gm_2k_low_lr": (4e-6, 8e-5, None)}
    table = final_loss_table(losses, names)
    text = iterate_comparison(losses, ["gm_2k", "gm_2k_low_lr"], names)
    for shown in (table, text):
        assert "gm_2k" not in shown
    assert f"| {names['gm_2k']} | 2e-05 |" in table
    assert f"The model of *{names['gm_2k_low_lr']}* ended above" in text


def test_the_forest_plot_calls_a_later_method_a_later_method(tmp_path):
    """GAIfO and BCO (``RewardVariant.lfo``) are later methods, not ablations, beside
    their row of the forest plot; an ablation stays an ablation."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from rse.report import forest_figure
    from rse.store import ResultsStore

    config = make_config("mover", "default")
    curves = {
        v: (np.arange(3.0), np.tile(np.linspace(0, 1, 3), (2, 1)))
        for v in ("gaifo", "dense_target")
    }
    store = ResultsStore(tmp_path, "mover", "default", config.hash())
    fig = forest_figure(config, store, curves, "default", [0, 1], "0" * 12)
    texts = [t.get_text().replace("\n", " ") for t in fig.axes[0].texts]
    assert "later method (not in the paper)" in texts
    assert "ablation (not in the paper)" in texts
    plt.close("all")


def test_saved_figures_reads_every_way_a_page_saves_one():
    """What a page's source saves, as ``make pages`` and the notebook tests count it: a
    figure by ``page.save``, by ``page.ablation_figure`` (its names a list or a
    variable), and the loss figure."""
    from rse.book import saved_figures

    text = (
        'page.save(fig, "a.png")\n'
        'page.ablation_figure(["dense", "gm"], "b.png")\n'
        'page.ablation_figure(costs, "c.png", "distance", "mean distance")\n'
        "page.loss_figure()\n"
        'page.save_table("d.png")\n'
    )
    assert saved_figures(text) == ["a.png", "b.png", "c.png", "losses.png"]
