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
# # A point mover avoiding an obstacle (§4.2, Fig. 4, 5)
#
# A point with position control must reach a target without running into an obstacle;
# agent, target and obstacle start at random. The demonstrations are state-only
# trajectories of a guide, and an LSTM predicts the next state from the last few; the
# agent is rewarded by a Gaussian of the prediction error, on the whole state (eq. 19)
# or on a selected part of it (eq. 20).


# %% tags=["parameters", "remove-input"]
profile = "default"  # smoke | default | paper (rse.configs.PROFILES)
seeds = None  # None: the seeds the book shows; or a count (0 … n-1), or a list: [3, 4, 5]
results_dir = None  # the results store; None: data/results
figures_dir = "figures/obstacle"  # figures and headline.json go here
jobs = 1  # agent runs trained in parallel processes

# %% tags=["remove-input"]
# %matplotlib inline
import gymnasium as gym
import matplotlib.pyplot as plt
from IPython.display import Markdown, display

from rse import pipeline
from rse.pages import Page
from rse.store import REPO_ROOT

page = Page.open("mover", profile, seeds, results_dir, figures_dir)
config, store = page.config, page.store

# %% tags=["remove-input"]
display(Markdown(page.opening("paper")))

# %% [markdown]
# ## Deviations from the paper
#
# 1. **Scripted, not human, demonstrations.** The paper used 800 "human-guided"
#    episodes. The figures here use as many (`demo_episodes`) of a scripted guide
#    (`rse.scripted_experts.MoverGuide`) that heads for the target, detours around the obstacle on
#    whichever side it happens to be, and plays imperfectly: a wandering heading and a
#    speed of its own each episode. Each demonstration ends when the mover reaches the
#    target (distance < 0.05), as the paper's demonstrations guide the mover *to* it; the
#    guide does not pause (`guide_pause_rate` and `demos_end_at_target` make a guide that
#    pauses at random and rests at the target to the episode's end, about 80% of its
#    states standing still, as an ablation).
#    `python -m rse.recorders mover` lets a person record their own (see the end of this
#    page).
# 2. **The environment's geometry is ours**: the paper gives none. Arena $[−1, 1]^2$, steps
#    of $0.02\,a$, an obstacle disc of radius 0.15 the point cannot enter (it stops on the
#    rim), starts at least 0.8 apart, the obstacle on the way half of the time.
# 3. **$s'$ of eq. 20 is the velocity $\dot p$** (state indices 2-3), the part of the state an
#    action sets directly; the paper does not say which part it predicted.
# 4. **LSTM**: two layers of 256 units as §4.2, but with PyTorch's tanh cells (the paper
#    says ReLU), no dropout, a history of 5 states.
# 5. **Scale of the profile**: the table after this list gives every field in which
#    this profile departs from the `paper` profile; replay as §6.3. DDPG as §6.3
#    otherwise (64-64, U(-0.003, 0.003) last layers, OU θ = 0.15, σ = 0.01), SB3's
#    defaults where the paper is silent.
# 6. **Score**: mean distance to the target over fixed evaluation episodes, normalized so
#    that a uniformly random policy scores 0 and the guide 1.
# 7. **The Gaussian reward squares the error.** Eq. 19 and 20 print
#    $\exp(−‖s_{t+1} − h‖_2 / 2σ^2)$. With $σ_1 = 0.005$ that is $\exp(−20000‖e‖)$: an error
#    of 0.001 already gives $e^{−20}$, so the reward is zero for every transition, the
#    guide's own included (the table below measures it). We read it as the usual Gaussian
#    $\exp(−‖e‖^2 / 2σ^2)$, for which σ is on the scale of the errors. The printed form runs
#    as an ablation (*LSTM (19), ‖e‖ unsquared as printed*), in the tables, not in Fig. 5.
# 8. **Step size against σ.** A full action moves the point 0.02 per step; $σ_1 = 0.005$
#    and $σ_2 = 0.002$ of eq. 19-20 are a quarter and a tenth of that: the rewards are
#    sharp on the scale of one step.
# 9. **The predictors are the paper's**: the LSTMs output $s_{t+1}$ (or $s'_{t+1}$)
#    directly. A residual form ($s_t$ plus a predicted change) let standing still outrank
#    the guide on eq. 20's reward in the reward check ({ref}`predictor-form`); it is an
#    ablation (`predictor_residual`).
# 10. **The dense reward is eq. 18 as printed**, which is maximal on the whole ray behind
#    the target, not at the target (section "Why the dense baseline stops short" below).
#    The ablation *Dense (18) without the obstacle term* ($−‖p − p_{tgt}‖$, the env's
#    `reward="target"`) is the control that tells a short budget from that.

# %% [markdown]
# **Scale of this profile**: every field where it departs from the `paper` profile.

# %% tags=["hide-input"]
display(Markdown(page.scale_table()))

# %% tags=["hide-input"]
display(Markdown(page.config_table()))

# %% [markdown]
# **Fig. 4**: the environment. The agent (green) moves to the target (red) around the
# obstacle (pink).

# %% tags=["hide-input"]
from rse.envs.mover import ARENA

env = gym.make(config.env_id, render_mode="rgb_array")
fig, axes = plt.subplots(1, 3, figsize=(9, 3.2), layout="constrained")
for ax, seed in zip(axes, range(3)):
    env.reset(seed=seed)
    ax.imshow(env.render(), extent=(-ARENA, ARENA, -ARENA, ARENA))
    ax.set(xlabel="x (arena units)", ylabel="y (arena units)", title=f"reset(seed={seed})")
page.caption(fig, [])
page.save(fig, "fig4_environment.png")
plt.show()

# %% [markdown]
# ## The demonstrations

# %% tags=["hide-input"]
handle = pipeline.ensure_expert(config, store)  # the expert and its stored result
guide, expert_result = handle.policy, handle.result
demos = pipeline.ensure_demos(config, store, guide)
page.describe_demos(demos)  # and, for a re-recording, what it is
print(
    f"guide: mean distance {expert_result['expert_distance']:.4f}, "
    f"random policy: {expert_result['random_distance']:.4f}"
)

# %% [markdown]
# A few demonstrated paths (agent positions, green) with their targets (red) and
# obstacles (pink circles).

# %% tags=["hide-input"]
fig, axes = plt.subplots(1, 4, figsize=(12, 3.2))
for ax, s in zip(axes, demos.states):
    ax.plot(s[:, 0], s[:, 1], color="tab:green", lw=1)
    ax.plot(*s[0, 4:6], "o", color="red")
    ax.add_patch(plt.Circle(s[0, 6:8], 0.15, color="hotpink", alpha=0.6))
    ax.set(xlim=(-1, 1), ylim=(-1, 1), aspect="equal", xticks=[], yticks=[])
page.caption(fig, ["demos"])
page.save(fig, "demonstrations.png")
plt.show()

# %% [markdown]
# ## The reward models
#
# Two LSTMs on the guide's transitions: one predicts the whole next state (eq. 19), one
# only its velocity ṗ (eq. 20).

# %% tags=["hide-input"]
models = page.state_models(demos)
page.loss_figure()

# %% tags=["hide-input"]
display(Markdown(page.final_loss_table(demos)))

# %% [markdown]
# How the rewards look on the guide's held-out episodes (not among the demonstrations:
# the best an agent can hope to match), on a random policy's and on standing still: mean
# and 95% bootstrap interval over episodes, per reward.

# %% tags=["hide-input"]
check = page.reward_check(guide)
display(Markdown(page.reward_check_table(check)))

# %% [markdown]
# ## The agents

# %% tags=["hide-input"]
curves = page.train(jobs)

# %% [markdown]
# **Fig. 5**: normalized score against training episodes; one panel per estimated
# reward, each with the hand-designed rewards dashed behind it, sharing axes; the
# estimated reward's seeds thin, every curve's mean and 95% t-band over seeds;
# dotted: a random policy's and the expert's level.

# %% tags=["hide-input"]
fig = page.score_figure("Mover with an obstacle (Fig. 5)")
page.save(fig, "fig5_scores.png")
plt.show()

# %% [markdown]
# **Final scores** of every curve, ablations included: each seed, the mean and its 95%
# t-interval over seeds, against what the paper's text says of each curve of Fig. 5
# (grey; `rse/report/paper_reference.toml` says how that was read).

# %% tags=["hide-input"]
fig = page.forest_figure()
page.save(fig, "final_scores.png")
plt.show()

# %% [markdown]
# ## Why the dense baseline stops short of the guide
#
# Eq. 18, $−‖p − p_{tgt}‖ + ‖p − p_{obs}‖$, is at most $‖p_{tgt} − p_{obs}‖$ (the triangle
# inequality), and equal to it on the whole ray from the obstacle through the target and
# beyond: an agent that runs past the target, away from the obstacle, loses nothing
# (`tests/test_mover.py` checks it on the env). The map below is eq. 18 over the arena of
# one start: its maximum is that ray (dashed). Our score, the mean distance *to the
# target*, does count the overshoot; so the dense curve can level off below the guide
# however long it trains. Two measurements tell that from a budget too short:
# `benchmarks/mover_paths.py` trains one agent on eq. 18 and one on the target term
# alone (`dense_target`, the ablation *Dense (18) without the obstacle term*: maximal at
# the target only) and follows their evaluation episodes (table after the map: where
# each comes closest, where it ends, how far behind the target; its agents are trained
# for the table, not the store's seed-0 runs, so their scores are not the forest plot's,
# see {ref}`batched-ddpg`); and the store's curves of *Dense (18) without the obstacle
# term*, at the same budget and seeds as dense (the forest plot above, and the
# **Control** line of the findings below).

# %% tags=["hide-input"]
import numpy as np

from rse.envs.mover import OBSTACLE_RADIUS

env = gym.make(config.env_id, render_mode="rgb_array")
MAP_SEED = 5  # a start with the obstacle between agent and target
obs, _ = env.reset(seed=MAP_SEED)
start, target, obstacle = obs[0:2], obs[4:6], obs[6:8]
xs = np.linspace(-ARENA, ARENA, 241)
px, py = np.meshgrid(xs, xs)
eq18 = -np.hypot(px - target[0], py - target[1]) + np.hypot(px - obstacle[0], py - obstacle[1])
eq18[np.hypot(px - obstacle[0], py - obstacle[1]) < OBSTACLE_RADIUS] = np.nan  # inside it
fig, ax = plt.subplots(figsize=(4.6, 3.8), layout="constrained")
im = ax.imshow(eq18, origin="lower", extent=(-ARENA, ARENA, -ARENA, ARENA), cmap="viridis")
ax.plot(*start, "o", color="tab:green", label="start")
ax.plot(*target, "o", color="red", label="target")
ax.add_patch(plt.Circle(obstacle, OBSTACLE_RADIUS, color="hotpink", label="obstacle"))
ray = (target - obstacle) / np.linalg.norm(target - obstacle)
ax.plot(*np.stack([target, target + 3 * ray]).T, "w--", lw=1, label="eq. 18's maximum")
ax.set(
    xlim=(-ARENA, ARENA),
    ylim=(-ARENA, ARENA),
    xlabel="x",
    ylabel="y",
    title=f"eq. 18 over the arena, reset(seed={MAP_SEED})",
)
ax.legend(loc="upper left", fontsize=7)
fig.colorbar(im, ax=ax, label="r_t of eq. 18")
page.caption(fig, [])
page.save(fig, "eq18_map.png")
plt.show()

# %% tags=["hide-input"]

paths_md = REPO_ROOT / "benchmarks" / "mover_paths.md"
if paths_md.exists():  # its title as bold text, not a heading of this page
    title, body = paths_md.read_text().split("\n", 1)
    display(Markdown(f"**{title.lstrip('# ')}**\n{body}"))
else:
    display(Markdown("(`benchmarks/mover_paths.md` not found: `python benchmarks/mover_paths.py`)"))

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
display(Markdown(page.later_methods(guide)))

# %% [markdown]
# ## What reproduced and what did not
#
# Generated from the store each time this page runs (`page.findings()`): the budget, the
# level the hand-designed baseline reached (this book counts the task learned when the
# 95% interval of its final score is at or above `config.learned_level`), and each
# claim's verdict by {ref}`the verdict rule <verdict-rule>`.

# %% tags=["hide-input"]
display(Markdown(page.findings()))

# %% [markdown]
# ## Recording your own demonstrations
#
# ```
# python -m rse.recorders mover --episodes 20 --out my_demos.npz
# ```
#
# opens a window with the environment; steer the green point with the mouse (it follows
# the pointer at the env's speed) or the arrow keys, `space` ends an episode early, `q`
# stops. The file holds state-only episodes as `rse.Demos`. To learn from them:
#
# ```
# python -m rse fit lstm --demos my_demos.npz --out my_lstm.pt --env rse/MoverObstacle-v0
# ```
#
# and wrap the env with `rse.EstimatedRewardWrapper(env, rse.EstimatedReward(model,
# psi="gaussian", scale=1 / (2 * 0.005**2)))`.
