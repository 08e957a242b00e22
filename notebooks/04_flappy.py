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
# # Flappy Bird from pixels (§4.3, Fig. 6)
#
# The agent sees four stacked 80×80 gray frames and decides every frame whether to flap.
# The demonstrations are, as the paper's, 10 episodes of an expert's frames together with the bird's
# absolute position; a CNN-LSTM learns to predict, from the frames, where the expert's
# bird will be next, and the agent is rewarded by a Gaussian of the distance between
# where its bird really is and that prediction (eq. 22):
# $r_t = \exp(−‖s'_{t+1} − h'(s_t)‖^2 / 2σ^2)$, $σ = 0.02$ on positions as fractions of the
# screen. DQN learns from that reward, from the game's own reward (eq. 21), and
# behaviour cloning learns from the expert's actions.


# %% tags=["parameters", "remove-input"]
profile = "default"  # smoke | default | paper (rse.configs.PROFILES)
seeds = None  # None: the seeds the book shows; or a count (0 … n-1), or a list: [3, 4, 5]
results_dir = None  # the results store; None: data/results
figures_dir = "figures/flappy"  # figures and headline.json go here
jobs = 1  # agent runs trained in parallel processes

# %% tags=["remove-input"]
# %matplotlib inline
import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from rse import pipeline
from rse.envs.flappy import SCREEN_HEIGHT
from rse.pages import Page
from rse.store_layout import model_key

page = Page.open("flappy", profile, seeds, results_dir, figures_dir)
config, store = page.config, page.store

# %% tags=["remove-input"]
display(Markdown(page.opening("paper")))

# %% [markdown]
# ## Deviations from the paper
#
# 1. **The game is ours, written to Lau (2017)'s rules.** `rse/FlappyBird-v0` follows
#    the physics and constants of yenchenlin/DeepLearningFlappyBird's game (screen
#    288×512 at 30 fps, gap 100, pipe speed −4, flap −9, gravity 1, fall speed at most
#    10, the same pipe heights, scoring and ground), but draws no sprites: the bird is an
#    ellipse in the sprite's 34×24 box (also its hit mask, where Lau uses the sprite's
#    alpha), pipes and ground are solid, on black. That is what Lau's preprocessing (gray,
#    then a threshold at 1) makes of the sprites anyway, except the wing animation and
#    the ground's texture, which are gone. Frames are sampled at 80×80 pixel centres with
#    rows as y (Lau resizes the transposed screen).
# 2. **A scripted expert.** The paper's τ is 10 episodes of the trained agent of Lau's
#    repository. Ours come from `rse.scripted_experts.FlappyPlanner`, which searches the next
#    `FlappyPlanner.horizon` frames of flap / no-flap with the game's own physics and
#    the pipes on screen; it passes every pipe within the episode limit. It reads the
#    game state, not the pixels; the reward model sees only the frames and the bird's
#    position, as in the paper.
# 3. **The CNN-LSTM is ours.** The paper calls its model an LSTM that predicts the
#    bird's absolute position from images and gives no sizes. Here each of the four
#    frames goes through a small CNN (16 filters 8×8 stride 4, 32 filters 4×4 stride 2,
#    128 ReLU features), the four feature vectors through an LSTM of 64 units, then a
#    linear layer gives the next position (x/288, y/512; x never changes); epochs and
#    batch in the config table, Adam 1e-3.
# 4. **The Gaussian squares the error**, as on the mover page (its deviation 7): eq. 22
#    prints $\exp(−‖e‖_2 / 2σ^2)$, which with $σ = 0.02$ is $\exp(−1250‖e‖)$, zero for any
#    error of more than a few pixels.
# 5. **DQN at the `default` scale.** §6.4's network exactly (SB3's `CnnPolicy`: 8×8/4,
#    4×4/2, 3×3/1 convolutions of 32/64/64 filters, 512 units, ReLU), the target network
#    updated every 100 steps, our reading of §4.3's "the update frequency of deep network
#    is 100 steps", Adam, ε from 0.1 (Lau) to 10⁻⁴ over the first half. The
#    frames per curve (the paper does not say how many; Lau trains for millions), the
#    replay memory (paper 2M; Lau 50k), batch and update frequency (paper 256; Lau 32
#    every frame), learning rate (Lau 1e-6) and frames before learning (Lau 100k) of
#    this profile are in the table after this list. The loss is §6.4's mean squared
#    error (`dqn.loss`; `"huber"` gives SB3's own Huber loss; no curve here uses it).
# 6. **Episodes end after `episode_steps` frames** (the config table) in training and
#    evaluation; the paper gives no limit.
# 7. **Score.** Pipes passed per evaluation episode (greedy policy, fixed seeds),
#    normalized so that a uniformly random policy scores 0 and the expert 1 (the expert
#    passes every pipe of an episode); Fig. 6 below shows the pipes.
# 8. **Behaviour cloning** uses the DQN's network with a logit per action, trained by
#    cross-entropy on the demonstrations (`bc_epochs`, `bc_batch_size`, Adam 1e-4).
# 9. **Seeds** (`book_seeds`; the scoreboard says how many): figures show each seed,
#    the mean and a 95% t-band over seeds; the claims use the 95% t-interval of
#    the paired differences.
# 10. **The `paper` profile** keeps §6.4's replay memory of 2M transitions. SB3's
#     buffer would store both observations of each (2 × 25.6 kB, about 100 GB); ours
#     (`rse.replay.FrameReplayBuffer`, every DQN on stacked frames) keeps each 80×80
#     frame once and samples exactly what SB3's buffer samples (tested, and a DQN trains
#     to bitwise the same network with either); the memory a `paper` task needs is in
#     the {ref}`cost table <cost-table>`.

# %% [markdown]
# **Scale of this profile**: every field where it departs from the `paper` profile.

# %% tags=["hide-input"]
display(Markdown(page.scale_table()))

# %% tags=["hide-input"]
display(Markdown(page.config_table()))

# %% [markdown]
# ## The game
#
# The screen as `render()` draws it, and the observation the agent gets at the same
# moment: the last four 80×80 frames, oldest first.

# %% tags=["hide-input"]
handle = pipeline.ensure_expert(config, store)  # the expert and its stored result
expert, expert_result = handle.policy, handle.result
env = gym.make(config.env_id, render_mode="rgb_array")
obs, info = env.reset(seed=config.eval_seed)
for _ in range(90):  # the first pipe on screen
    obs, _, terminated, _, info = env.step(expert([info])[0])
fig, axes = plt.subplots(1, 5, figsize=(12, 3.6), gridspec_kw={"width_ratios": [1.6, 1, 1, 1, 1]})
axes[0].imshow(env.render())
axes[0].set(xticks=[], yticks=[], title="screen (288×512)")
for k, ax in enumerate(axes[1:]):
    ax.imshow(obs[k], cmap="gray", vmin=0, vmax=255)
    ax.set(xticks=[], yticks=[], title=f"frame t−{3 - k}")
page.caption(fig, [])
page.save(fig, "frames.png")
plt.show()

# %% [markdown]
# ## The expert's demonstrations

# %% tags=["hide-input"]
demos = pipeline.ensure_demos(config, store, expert)
page.describe_demos(demos)  # and, for a re-recording, what it is
print(
    f"expert: {expert_result['expert_pipes']:.1f} pipes per evaluation episode, "
    f"random policy: {expert_result['random_pipes']:.1f}"
)

# %% [markdown]
# ## The reward model
#
# The CNN-LSTM's training loss (squared error of the position, as fractions of the
# screen).

# %% tags=["hide-input"]
models = page.state_models(demos)
model = models["lstm"]
page.loss_figure()

# %% [markdown]
# Predicted against true next height of the bird on an episode the model has not seen
# (the expert's, from an evaluation seed), and on a uniformly random policy's.

# %% tags=["hide-input"]
rng = np.random.default_rng(0)
held_out = {
    "expert (held-out episode)": pipeline.rollout(
        config, expert, [config.eval_seed], progress=False
    ),
    "random policy": pipeline.rollout(
        config, lambda o: rng.integers(0, 2, len(o)), [config.eval_seed], progress=False
    ),
}
fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
for ax, (title, d) in zip(axes, held_out.items()):
    windows, _, _ = d.transitions(history=1)
    predicted = model.predict(windows[:, -1])[:, 1] * SCREEN_HEIGHT
    true = d.next_positions()[:, 1] * SCREEN_HEIGHT
    shown = slice(0, 300)
    ax.plot(true[shown], label="true y of the bird at t+1", color="k")
    ax.plot(predicted[shown], label="predicted (the expert's)", color="tab:orange", ls="--")
    rms = np.sqrt(np.mean((predicted - true) ** 2))
    ax.set(xlabel="frame", ylabel="y (pixels, down)", title=f"{title}: RMS error {rms:.1f} px")
    ax.invert_yaxis()
axes[0].legend(fontsize=8)
page.caption(fig, [model_key("lstm")])
page.save(fig, "predicted_positions.png")
plt.show()

# %% [markdown]
# What the estimated reward pays on the planner's held-out episodes (not among the
# demonstrations; the bird always moves, so their "moving phase" is the whole episode),
# on a uniformly random policy's and on never flapping (the bird falls to the ground).

# %% tags=["hide-input"]
check = page.reward_check(expert)
display(Markdown(page.reward_check_table(check)))

# %% [markdown]
# And on two scripted policies that ignore the pipes: one that hovers near the height
# the expert flies at (flap whenever the bird is below y = 180 px and not rising), one
# lower (y = 250 px). Mean reward per frame, frames until the crash, and the return of
# the episode, over the evaluation seeds.


# %% tags=["hide-input"]
class Hover:
    """Flap whenever the bird is below ``y`` pixels and not rising (reads ``info``)."""

    uses_info = True

    def __init__(self, y: int) -> None:
        self.y = y

    def __call__(self, infos):
        return np.array([int(i["bird_y"] > self.y and i["bird_speed"] >= 0) for i in infos])


rows = [
    "| policy | reward per frame | frames (to a crash or the limit) | return |",
    "|---|---|---|---|",
]
for name, policy in {
    "expert": expert,
    "hover at y=180": Hover(180),
    "hover at y=250": Hover(250),
}.items():
    d = pipeline.rollout(config, policy, config.eval_seeds, progress=False)
    windows, _, actions = d.transitions(history=1)
    reward = pipeline.estimated_reward(config, store, config.variant("lstm"), model=model)
    r = reward(windows, actions, d.next_positions())
    length = np.mean([len(s) - 1 for s in d.states])
    rows.append(f"| {name} | {r.mean():.3f} | {length:.0f} | {r.sum() / d.n_episodes:.1f} |")
display(Markdown("\n".join(rows)))

# %% [markdown]
# ## The agents
#
# DQN on the dense reward (eq. 21) and on the LSTM reward (eq. 22); behaviour cloning.
# Each is evaluated every `eval_every_steps` training frames by the pipes its greedy
# policy passes in the same `eval_episodes` games.

# %% tags=["hide-input"]
curves = page.train(jobs)

# %% [markdown]
# **Fig. 6**: pipes passed per evaluation episode against agent steps (one per frame);
# one panel per estimated reward, each with the hand-designed rewards and BC dashed
# behind it, sharing axes; the estimated reward's seeds thin, every curve's mean and 95%
# t-band over seeds; dotted: a random policy's and the expert's level.

# %% tags=["hide-input"]
fig = page.score_figure("Flappy Bird (Fig. 6)", key=config.measure)
page.save(fig, "fig6_pipes.png")
plt.show()

# %% [markdown]
# **Final scores** of every curve, ablations included: each seed, the mean and its 95%
# t-interval over seeds, against what the paper's text says of each curve of Fig. 6
# (grey; `rse/report/paper_reference.toml` says how that was read).

# %% tags=["hide-input"]
fig = page.forest_figure(config.measure)
page.save(fig, "final_scores.png")
plt.show()

# %% tags=["hide-input"]
headline = page.report()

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

# %% [markdown]
# ## Recording your own demonstrations
#
# ```
# python -m rse.recorders flappy --episodes 10 --out my_flappy.npz
# ```
#
# opens the game in a window; `space` or the up arrow flaps, a crash ends the game, `q`
# stops. The file holds the frames, your actions and the bird's positions as
# `rse.Demos`. To learn the reward from them:
#
# ```python
# import gymnasium as gym
# import rse
# demos = rse.Demos.load("my_flappy.npz", state_shape=(4, 80, 80))
# model = rse.fit_state_model("cnn_lstm", demos, epochs=5)
# reward = rse.EstimatedReward(model, psi="gaussian", scale=1 / (2 * 0.02**2))
# env = rse.EstimatedRewardWrapper(
#     gym.make("rse/FlappyBird-v0"), reward, target_key="bird_position"
# )
# ```
