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
# # Reacher to a fixed point (§4.1.1, Fig. 2a, 3, 8)
#
# A two-link arm must bring its end effector to the fixed target (0.1, 0.1). An expert
# (DDPG on the dense reward) provides **state-only** demonstrations; a generative model
# (an autoencoder of expert states) is fit to them, and new DDPG agents learn from
# $−\tanh(β‖s_{t+1} − g(s_{t+1})‖)$ alone. This page trains every curve of Fig. 2a,
# draws the reward maps of Fig. 3 and the demonstrations of Fig. 8, and checks the
# paper's claims against the numbers.


# %% tags=["parameters", "remove-input"]
profile = "default"  # smoke | default | paper (rse.configs.PROFILES)
seeds = None  # None: the seeds the book shows; or a count (0 … n-1), or a list: [3, 4, 5]
results_dir = None  # the results store; None: data/results
figures_dir = "figures/reacher_fixed"  # figures and headline.json go here
jobs = 1  # agent runs trained in parallel processes

# %% tags=["remove-input"]
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from rse import pipeline
from rse.envs.reacher import FIXED_TARGET, LINK_LENGTHS, states_at_end_effector
from rse.pages import Page
from rse.plots import reward_map, show_reward_maps
from rse.store_layout import model_key

page = Page.open("reacher_fixed", profile, seeds, results_dir, figures_dir)
config, store = page.config, page.store

# %% tags=["remove-input"]
display(Markdown(page.opening("paper")))

# %% [markdown]
# ## Deviations from the paper
#
# 1. **Action cost.** The paper's $r^{env}$ is $−‖a_t‖$ with $a ∈ [−1, 1]^2$. With it, moving
#    at full speed costs about what it gains in distance over DDPG's 100-step horizon
#    (γ = 0.99), and DDPG on the dense reward learns far less with the printed form (the
#    ablation curve below, *Dense (6), $r^{env}$ = −‖a‖ as written*, measures how much); we use
#    $r^{env} = −0.05‖a‖ = −‖d\theta‖$, the norm of the commanded angle change in radians
#    (`action_cost_weight`; the env takes `action_cost_weight=1.0` for the printed form).
# 2. **Scale of the profile.** The table after this list gives every field in which
#    this profile departs from the `paper` profile, which restores every value the paper
#    gives (the paper does not give the length of Fig. 2a's axis: the `paper` profile's
#    agent episodes are our guess). Replay buffer as §6.1.
# 3. **Normalized score.** The paper normalizes "to a minimum (0) and a maximum (1)".
#    We map the mean end-effector distance of a uniformly random policy to 0 and that of
#    our expert to 1, both over the same fixed evaluation episodes; above 1 is better
#    than the expert. The raw mean distances are reported too.
# 4. **Seeds.** Each curve is drawn per seed with their mean and a 95% t-band
#    over seeds; the claims use the 95% t-interval of the paired differences. The paper
#    shows one run per curve.
# 5. **Simulator.** pybullet's `mjcf/reacher.xml` (the roboschool model) instead of
#    roboschool, whose pybullet port no longer imports. Position control (gain 1) puts
#    each joint at $θ + 0.05\,a$ within one 0.01 s physics step. The elbow stops at
#    ±3.0 rad (the model's limit; the paper writes [-π, π]).
# 6. **DDPG details the paper leaves open** (the config table's `ddpg` row): the
#    learning rate of actor and critic, τ and γ are stable-baselines3's defaults; the
#    batch (64) and `learning_starts` (1,000 first steps, which act uniformly at random)
#    are ours, not SB3's (256 and 100); SB3's OU process has dt = 0.01.
# 7. **GM training.** Inputs are standardized with the demonstrations' statistics
#    (saved with the model); the loss is the squared error in the environment's units
#    (eq. 2), and the reward's norm is taken in those units too. Adam, learning rate 1e-3
#    (the paper gives none; the $\tau^{2k}$ GM at 10⁻⁴ is an ablation, at the end of the
#    results).
# 8. **Behaviour cloning.** The DDPG actor's shape (400-300, tanh) regressed by mean
#    squared error on $\tau^{2k}$'s (state, action) pairs for `bc_epochs` epochs (the config
#    table); evaluated once, so its
#    curve is flat, as in the paper.
# 9. **Fig. 3.** The paper averages over "1000 different states" per end-effector
#    position without saying how they are drawn. We take either elbow solution and joint
#    velocities drawn from the demonstrations' own. (With velocities uniform over the
#    action's range instead, almost every such state is far from the expert's, which
#    mostly rests at the target, and both GM maps are −1 nearly everywhere.)

# %% [markdown]
# **Scale of this profile**: every field where it departs from the `paper` profile.

# %% tags=["hide-input"]
display(Markdown(page.scale_table()))

# %% [markdown]
# The config of this profile. Every field names the part of the paper it comes from
# (`rse/configs/`); fields marked "not in the paper" are our choices.

# %% tags=["hide-input"]
display(Markdown(page.config_table()))

# %% [markdown]
# ## The expert and its demonstrations
#
# The paper's expert is a DDPG agent trained with the dense reward for 1000 episodes;
# $\tau^{2k}$ holds the states of 2000 of its episodes and $\tau^{1k}$ 1000 of those at random. Our
# expert trains for `expert_episodes` episodes (see the config). The normalized score of
# Fig. 2a maps the mean end-effector distance of a uniformly random policy to 0 and the
# expert's to 1, both measured on the same evaluation episodes.

# %% tags=["hide-input"]
handle = pipeline.ensure_expert(config, store)  # the expert and its stored result
expert, expert_result = handle.policy, handle.result
demos = pipeline.ensure_demos(config, store, expert)
demos_1k = pipeline.demo_subset(config, demos)
page.describe_demos(demos)  # and, for a re-recording, what it is
page.describe_expert(expert_result)

# %% [markdown]
# **Fig. 8**: end-effector positions of every demonstrated state (blue, α = 0.01) and the
# target (red). Most states sit at the target: the expert gets there in a few dozen
# steps and stays for the rest of the 500.


# %% tags=["hide-input"]
def end_effector(d):
    s = d.all_states()
    return s[:, 7:9] + s[:, 5:7]


fig, axes = plt.subplots(1, 2, figsize=(7, 3.6), layout="constrained")
for ax, (title, d) in zip(axes, [(r"$\tau^{2k}$", demos), (r"$\tau^{1k}$", demos_1k)]):
    p = end_effector(d)
    ax.scatter(p[:, 0], p[:, 1], s=1, alpha=0.01, color="tab:blue", rasterized=True)
    ax.plot(*FIXED_TARGET, "o", color="red", ms=5)
    reach = sum(LINK_LENGTHS)
    ax.set(
        xlim=(-reach, reach),
        ylim=(-reach, reach),
        aspect="equal",
        title=f"{title} ({d.n_episodes} episodes)",
        xlabel="end effector x (m)",
        ylabel="end effector y (m)",
    )
page.caption(fig, ["expert", "demos"])
page.save(fig, "fig8_demonstrations.png")
plt.show()

# %% [markdown]
# ## The reward models
#
# Three autoencoders 400-300-400 (eq. 2), each fit by mean squared error: on $\tau^{2k}$ (for
# eq. 8 and 9), on $\tau^{1k}$ (eq. 10), and on $[s_{t+1}, a_t]$ of $\tau^{2k}$ (eq. 11).

# %% tags=["hide-input"]
models = page.state_models(demos)
page.loss_figure()

# %% tags=["hide-input"]
display(Markdown(page.final_loss_table(demos)))

# %% [markdown]
# **Fig. 3**: reward per end-effector position, averaged over `map_states` states with
# the end effector there (either elbow solution, joint velocities drawn from the
# demonstrations), as the paper averages over 1000 states. Panels (b)-(d) share one
# colour scale, as the paper's; it is logarithmic in the distance from the lowest
# reward, so that values just above −1 are told apart.

# %% tags=["hide-input"]
grid = np.linspace(-0.22, 0.22, config.map_grid)
reach = sum(LINK_LENGTHS)


demo_velocities = demos.all_states()[:, 3:5]


def make_states(points, rng):
    return states_at_end_effector(points, config.map_states, rng, demo_velocities)


def distance_of(states):
    return np.linalg.norm(states[:, 7:9], axis=1)


def gm_reward(model):
    # the GM (8) reward (ψ, β) of this model, as the pipeline builds it
    reward = pipeline.estimated_reward(config, store, config.variant("gm"), model=model)
    return lambda s: reward(s[:, None], None, s)


maps = {
    "(a) dense (6)": reward_map(lambda s: -distance_of(s), make_states, grid, reach),
    "(b) sparse (7)": reward_map(
        lambda s: -np.tanh(config.alpha * distance_of(s)), make_states, grid, reach
    ),
    r"(c) GM $\tau^{2k}$": reward_map(gm_reward(models["gm_2k"]), make_states, grid, reach),
    r"(d) GM $\tau^{1k}$": reward_map(gm_reward(models["gm_1k"]), make_states, grid, reach),
}
fig = show_reward_maps(maps, grid, FIXED_TARGET, shared=list(maps)[1:])
page.caption(fig, [model_key(m.name) for m in config.state_models])
page.save(fig, "fig3_reward_maps.png")
plt.show()
peak = {
    k: grid[np.array(np.unravel_index(np.nanargmax(m), m.shape))[::-1]] for k, m in maps.items()
}
display(
    Markdown(
        "\n".join(
            f"- {k}: highest reward at {np.round(p, 3)}, "
            f"{np.linalg.norm(p - FIXED_TARGET):.3f} from the target"
            for k, p in peak.items()
        )
    )
)

# %% [markdown]
# **The reward check**, computed by the pipeline before any agent trains: each GM
# reward per step (ψ of the model's error, without $r^{env}$) on expert episodes the models
# never saw, on their moving phase, on a uniformly random policy and on standing still,
# mean [95% bootstrap interval] over episodes.

# %% tags=["hide-input"]
check = page.reward_check(expert)
display(Markdown(page.reward_check_table(check)))

# %% [markdown]
# ## The agents
#
# One DDPG agent per reward and seed (§6.1: 400-300 actor and critic, tanh output,
# last layers from U(-0.003, 0.003), OU noise θ = 0.15, σ = 0.01). Each is evaluated
# every `eval_every_episodes` training episodes on the same `eval_episodes` start states
# by its mean end-effector distance, whatever reward it learns from. Finished runs are
# read from the store; missing ones are trained here.

# %% tags=["hide-input"]
curves = page.train(jobs)

# %% [markdown]
# **Fig. 2a**: normalized score against training episodes; one panel per estimated
# reward, each with the hand-designed rewards and BC dashed behind it, sharing axes; the
# estimated reward's seeds thin, every curve's mean and 95% t-band over seeds;
# dotted: a random policy's and the expert's level.

# %% tags=["hide-input"]
fig = page.score_figure("Reacher to a fixed point (Fig. 2a)")
page.save(fig, "fig2a_scores.png")
plt.show()

# %% [markdown]
# **Final scores** of every curve, ablations included: each seed, the mean and its 95%
# t-interval over seeds, against what the paper's text says of each curve of Fig. 2a
# (grey; `rse/report/paper_reference.toml` says how that was read).

# %% tags=["hide-input"]
fig = page.forest_figure()
page.save(fig, "final_scores.png")
plt.show()

# %% [markdown]
# **Ablation (deviation 1)**: the dense reward with the action cost as the paper writes
# it, $−‖a‖$, beside the dense reward with ours, $−0.05‖a‖$; y-axis: mean end-effector
# distance over the evaluation episodes (lower is better).

# %% tags=["hide-input"]
costs = ["dense", *(v.name for v in config.variants if v.action_cost_weight is not None)]
page.ablation_figure(costs, "ablation_action_cost.png", "distance", "mean distance to target")

# %% [markdown]
# **Ablation (deviation 7)**: the $\tau^{2k}$ GM fit at a tenth of the learning rate (10⁻⁴;
# the paper gives none), the same epochs and batch, and GM (9) on it, beside GM (9)
# on the GM at 10⁻³ and the dense reward. Where each fit ended is in the table of final
# losses above; what each reward pays the held-out expert, in the reward check. The
# claim below is §4.1.1's "near dense", by the scoreboard's rule, on this variant (not a
# scoreboard row: the learning rate is not the paper's).

# %% tags=["hide-input"]
page.ablation_figure(["dense", "gm_env", "gm_env_low_lr"], "ablation_learning_rate.png")
display(Markdown(page.iterate_comparison(["gm_env", "gm_env_low_lr"], demos)))
display(Markdown(page.ablation_claims()))

# %% tags=["hide-input"]
headline = page.report()

# %% [markdown]
# ## Against later methods
#
# Not in the paper: the state-only methods that came after it, on the same
# demonstrations (states only), seeds and budget (`rse.lfo`; how each runs, with its
# settings, opens the section), set against GM with $r^{env}$ (9), the estimated reward
# §4.1.1 singles out ("The proposed method, especially 'GM with $r_t^{env}$', manages to
# achieve a score nearing that of the dense reward"). Final normalized scores with their
# 95% t-intervals over seeds; each method's paired difference from GM (9), P(GM (9) >
# method) over seed pairs, and which is above (an interval clear of 0). Then what
# GAIfO's learned reward pays the reward check's policies at the end of training.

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
