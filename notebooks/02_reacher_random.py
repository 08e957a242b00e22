# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Reacher to a random point (§4.1.2, Fig. 2b)
#
# The arm of the fixed-target reacher, now with a target drawn anew in [-0.27, 0.27]²
# every episode (some out of reach), and without the end effector's position relative to
# the target in the state. A GM of states no longer describes the task, since where the
# expert's states lie depends on the target; the paper turns to **temporal sequence
# prediction**: predict the expert's next state from the current one (NS, eq. 15), from a
# finite history (LSTM, eq. 16), or from the state and the action (FM, eq. 17), and
# reward the agent by $\tanh(−γ‖s_{t+1} − \text{prediction}‖) + r^{env}$.


# %% tags=["parameters", "remove-input"]
profile = "default"  # smoke | default | paper (rse.configs.PROFILES)
seeds = None  # None: the seeds the book shows; or a count (0 … n-1), or a list: [3, 4, 5]
results_dir = None  # the results store; None: data/results
figures_dir = "figures/reacher_random"  # figures and headline.json go here
jobs = 1  # agent runs trained in parallel processes

# %% tags=["remove-input"]
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from rse import pipeline, report
from rse.configs import make_config
from rse.envs.reacher import LINK_LENGTHS, RANDOM_TARGET_RANGE, forward_kinematics
from rse.pages import Page

page = Page.open("reacher_random", profile, seeds, results_dir, figures_dir)
config, store = page.config, page.store

# %% tags=["remove-input"]
display(Markdown(page.opening("paper")))

# %% [markdown]
# ## Deviations from the paper
#
# 1. **Action cost, simulator, DDPG details, normalized score, seeds, BC**: as on the
#    fixed-target page (its deviations 1 and 3-8): $r^{env}$ = −0.05‖a‖; pybullet's
#    reacher; SB3's defaults where the paper is silent; 0 = random policy and 1 = our
#    expert on the same evaluation episodes; mean and 95% interval over seeds.
# 2. **Scale of the profile**: the table after this list gives every field in which
#    this profile departs from the `paper` profile (the paper's expert is "an agent
#    trained with the dense reward", 1000 episodes in §4.1.1; the paper gives batch and
#    epochs only for the GM, 16 and 50, and we use them for every state model; the LSTM
#    as first read, an ablation now, trains fewer epochs: the table gives them).
# 3. **LSTM history.** The paper feeds "a finite state history" without its length; we
#    use the last 5 states (`lstm_history`), padded with s_0 at the start of an episode.
#    The LSTM's cells use tanh (PyTorch's); dropout 0.3 between the two layers.
# 4. **All estimated rewards add $r^{env}$**, as eq. 14-17 write.
# 5. **LSTM (16) predicts the change of the state.** §3.2.2 has the predictors output
#    $s_{t+1}$; NS and FM do. LSTM (16) outputs $s_{t+1} − s_t$, added to $s_t$: of four
#    readings of footnote 5 (dropout between the layers or on their inputs; $s_{t+1}$ or
#    its change), it is the first that passes its reward check at the paper's 50 epochs,
#    by a rule committed before any of them ran, which reads the check alone
#    (`benchmarks/lstm_readings.py`; the readings are measured after the reward check
#    below). The first reading, $s_{t+1}$ outright, is kept as the ablation
#    `LSTM as first read`: its reward fails its check.

# %% [markdown]
# **Scale of this profile**: every field where it departs from the `paper` profile.

# %% tags=["hide-input"]
display(Markdown(page.scale_table()))

# %% tags=["hide-input"]
display(Markdown(page.config_table()))

# %% [markdown]
# ## The expert and its demonstrations

# %% tags=["hide-input"]
handle = pipeline.ensure_expert(config, store)  # the expert and its stored result
expert, expert_result = handle.policy, handle.result
demos = pipeline.ensure_demos(config, store, expert)
page.describe_demos(demos)  # and, for a re-recording, what it is
page.describe_expert(expert_result)

# %% [markdown]
# Where the expert's episodes end: the end effector after the last step (blue) against
# each episode's target (grey lines join them). Targets beyond the arm's reach (circle)
# cannot be reached; the expert should stop on the rim in their direction.

# %% tags=["hide-input"]
last = np.stack([s[-1] for s in demos.states])
theta1 = np.arctan2(last[:, 1], last[:, 0])
_, p_ee = forward_kinematics(theta1, last[:, 2])
targets = last[:, 5:7]
fig, ax = plt.subplots(figsize=(4.2, 4.2))
shown = slice(0, 300)
for t, e in zip(targets[shown], p_ee[shown]):
    ax.plot([t[0], e[0]], [t[1], e[1]], color="0.8", lw=0.5)
ax.scatter(*targets[shown].T, s=4, color="red", label="target")
ax.scatter(*p_ee[shown].T, s=4, color="tab:blue", label="end effector, last step")
ax.add_patch(plt.Circle((0, 0), sum(LINK_LENGTHS), fill=False, ls="--", color="0.5"))
r = RANDOM_TARGET_RANGE
ax.set(
    xlim=(-r, r),
    ylim=(-r, r),
    aspect="equal",
    title=f"first 300 of {demos.n_episodes}",
    xlabel="x (m)",
    ylabel="y (m)",
)
ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
page.caption(fig, ["expert", "demos"])
page.save(fig, "demonstrations.png")
plt.show()

# %% [markdown]
# ## The reward models
#
# GM (400-300-400 autoencoder), NS (state → next state, 400-300-400), LSTM (history →
# the change to the next state: two LSTM layers of 128 units, 30% dropout, a 40-unit
# ReLU layer; as first read, → next state) and FM ((state, action) → next state,
# 400-300-400), all fit by squared error to τ.

# %% tags=["hide-input"]
models = page.state_models(demos)
page.loss_figure()

# %% tags=["hide-input"]
display(Markdown(page.final_loss_table(demos)))

# %% [markdown]
# What each estimated reward (without $r^{env}$) pays on the expert's held-out episodes
# (not among the demonstrations), on a uniformly random policy's and on standing still: a
# reward that teaches the task pays the expert most.

# %% tags=["hide-input"]
check = page.reward_check(expert)
display(Markdown(page.reward_check_table(check)))

# %% [markdown]
# **Which reading of footnote 5 is LSTM (16).** Each reading fitted with seed 0 on the
# same demonstrations, screened over its first epochs and, where it passed, fitted on to
# the full fit's epochs (the rule's counts are in `benchmarks/lstm_readings.py`; *epochs
# fitted* below), measured after every epoch on the check's held-out episodes: the median error
# $‖s_{t+1} − \text{prediction}‖$ in eval mode (what the reward reads) and with dropout
# on, and its reward on the three policies above. A reading passes at an epoch when its
# eval-mode error is no more than its train-mode error and its check passes; the
# readings at their last fitted epoch, and what the rule decided
# (`python benchmarks/lstm_readings.py`; every epoch is in
# {ref}`the engineering notes <lstm-eval-train>`):

# %% tags=["hide-input"]
display(Markdown(page.lstm_readings()))

# %% [markdown]
# ## The agents
#
# DDPG as §6.1 on each reward, evaluated every `eval_every_episodes` episodes by the
# mean end-effector distance over fixed evaluation episodes (their targets included).

# %% tags=["hide-input"]
curves = page.train(jobs)

# %% [markdown]
# **Fig. 2b**: normalized score against training episodes; one panel per estimated
# reward, each with the hand-designed rewards and BC dashed behind it, sharing axes; the
# estimated reward's seeds thin, every curve's mean and 95% t-band over seeds;
# dotted: a random policy's and the expert's level.

# %% tags=["hide-input"]
fig = page.score_figure("Reacher to a random point (Fig. 2b)")
page.save(fig, "fig2b_scores.png")
plt.show()

# %% [markdown]
# **Final scores** of every curve, ablations included: each seed, the mean and its 95%
# t-interval over seeds, against what the paper's text says of each curve of Fig. 2b
# (grey; `rse/report/paper_reference.toml` says how that was read).

# %% tags=["hide-input"]
fig = page.forest_figure()
page.save(fig, "final_scores.png")
plt.show()

# %% [markdown]
# **Ablation: the LSTM without dropout.** Footnote 5's 30% dropout is only on while
# the LSTM trains; the reward reads it in eval mode. The table of final losses above
# gives both losses (eval mode, and the mean of its draws with dropout on) and says when
# they part. `LSTM as first read, no dropout` is the first reading's fit (epochs, batch,
# learning rate, demonstrations) with no dropout, and DDPG on it at the same seeds and
# budget. The claims below are §4.1.2's "best results" sentence, by the scoreboard's
# rule, on this variant (not scoreboard rows: footnote 5 gives the dropout).
#
# **Why the LSTM as first read fails its check.** Its eval-mode predictions are far
# worse than those of any dropout mask it trained on
# ({ref}`the engineering notes <lstm-eval-train>` measure it and show why), so its reward
# pays the held-out expert less than standing still. The figure sets it beside LSTM (16),
# the reading that replaced it, and beside the first reading without dropout.

# %% tags=["hide-input"]
page.ablation_figure(
    ["dense", "ns", "lstm_residual", "lstm", "lstm_no_dropout"], "ablation_dropout.png"
)
display(Markdown(page.ablation_claims()))
# a passing check is not an agent that learns: LSTM (16) against the no-dropout fit
finals = report.final_scores(curves, config.final_evaluations)
pair = ("lstm_residual", "lstm_no_dropout")
if set(pair) <= finals.keys() and not set(pair) & report.failing_rewards(config, store).keys():
    ours, other = (finals[v] for v in pair)
    mean, half = report.difference(ours, other)
    display(
        Markdown(
            f"Both rewards pass their check. LSTM (16)'s agents end at {ours.mean():.2f}, "
            f"the first reading without dropout's at {other.mean():.2f} ({len(ours)} seeds; "
            f"paired difference {mean:+.2f} ± {half:.2f}, 95% t-interval). "
            + (
                "The check ranks three fixed policies; it does not measure how a reward "
                "rises along the way an agent learns, and DDPG learns less on LSTM (16)'s."
                if mean + half < 0
                else "Their agents are not told apart at these seeds."
            )
        )
    )

# %% tags=["hide-input"]
headline = page.report()

# %% [markdown]
# ## Against later methods
#
# Not in the paper: the state-only methods that came after it, on the same
# demonstrations (states only), seeds and budget (`rse.lfo`; how each runs, with its
# settings, opens the section). Final normalized scores with their 95% t-intervals
# over seeds; each method's paired difference from the paper's best estimated reward,
# P(paper's > method) over seed pairs, and which is above (an interval clear of 0). Then
# what GAIfO's learned reward pays the reward check's policies at the end of training.

# %% tags=["hide-input"]
display(Markdown(page.later_methods(expert)))

# %% [markdown]
# ## What reproduced and what did not
#
# Generated from the store each time this page runs (`page.findings()`): the budget, the
# level the hand-designed baseline reached (this book counts the task learned when the
# 95% interval of its final score is at or above `config.learned_level`), and each
# claim's verdict by {ref}`the verdict rule <verdict-rule>`. A claim
# whose runs the store lacks (at other seeds or profiles) is not listed.

# %% tags=["hide-input"]
display(Markdown(page.findings()))
dense_final = headline["final_score"].get(config.baseline, {}).get("mean", 0.0)
paper_episodes = make_config(config.experiment, "paper").expert_episodes
if dense_final > 1:  # (0.0 while the store lacks the baseline's runs)
    episodes = f"{config.expert_episodes:,} episodes" + (
        f"; the paper's {paper_episodes:,}" if paper_episodes != config.expert_episodes else ""
    )
    display(
        Markdown(
            f"**The expert is weaker than the baseline.** The dense reward's agents end at "
            f"{dense_final:.2f} on a scale where our expert (DDPG on the same reward, "
            f"{episodes}) is 1. The estimated rewards learn from demonstrations of a policy "
            'worse than the baseline they are compared with, so "near the dense reward" '
            "asks them to do better than the policy they imitate; behaviour cloning copies "
            "the same weaker policy."
        )
    )
