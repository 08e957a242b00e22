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
# # Super Mario Bros 1-1 from gameplay video (§4.4, Fig. 7)
#
# The agent sees four stacked 42×42 gray frames and picks one of 14 button
# combinations, held for 6 emulator frames. The demonstrations are gameplay videos of
# cleared games, frames only: a 3D-CNN learns to predict the next frame from the four
# before it, and the agent is paid for transitions the model predicts well, either
# $1 − ‖s_{t+1} − h(s_t)‖$ (eq. 27, \"naïve\") or $\max(0, ζ − ‖s_{t+1} − h(s_t)‖)$
# (eq. 28), with ζ the error of standing still at the start. A2C learns from these, from
# no reward (eq. 23), from the distance moved (eq. 24), from the score (eq. 25) and from
# the curiosity of Pathak et al. (2017) (eq. 26).


# %% tags=["parameters", "remove-input"]
profile = "default"  # smoke | default | paper (rse.configs.PROFILES)
seeds = None  # None: the seeds the book shows; or a count (0 … n-1), or a list: [3, 4, 5]
results_dir = None  # the results store; None: data/results
figures_dir = "figures/mario"  # figures and headline.json go here
jobs = 1  # agent runs trained in parallel processes

# %% tags=["remove-input"]
# %matplotlib inline
import tempfile

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from rse import pipeline
from rse.envs.mario import FRAME_SIZE, standing_still
from rse.evaluation import play_transitions
from rse.pages import Page
from rse.report import error_table
from rse.store_layout import model_key
from rse.video import demos_from_videos

page = Page.open("mario", profile, seeds, results_dir, figures_dir)
config, store = page.config, page.store

# %% tags=["remove-input"]
display(Markdown(page.opening("paper")))

# %% [markdown]
# ## Deviations from the paper
#
# 1. **The videos are a rule-based player's, not people's.** The paper used 15 videos
#    of cleared games by five people (the paper's 25,000 frames). Ours are as many games of
#    `rse.scripted_experts.MarioRunner`, which reads the game's RAM every frame, runs right and
#    jumps for enemies, walls and 1-1's three pits, with per-game imperfections (jump
#    length and timing, short pauses); games that do not clear the stage are left out,
#    as the paper's were. Each game is encoded to an ordinary H.264 mp4 and the
#    demonstrations are read back from the files (`rse.video.demos_from_videos`), the
#    route a person's gameplay video takes (see the end of this page). The videos are not
#    committed; they are re-recorded from their seeds (the game and the player are
#    deterministic) and the demonstrations' checksum is checked.
# 2. **A2C, not A3C.** stable-baselines3 has A3C's synchronous form: 20 environments
#    (Pathak's 20 workers) step together in subprocesses, 20-step rollouts, Adam at
#    1e-4, entropy 0.01, gradient norm 40 (Pathak et al.'s settings; the paper gives
#    none). Pathak's network has an LSTM of 256 after its four convolutions; SB3's A2C is
#    not recurrent, so a 256-unit ELU layer stands there.
# 3. **At the `default` profile the model learns from frames 6 apart**, the agent's own
#    spacing; the paper's are 36 apart "as humans cannot play as fast as an RL agent",
#    with the agent's left at 6. We measured that choice
#    (`benchmarks/mario_frame_skip.py`, results in `benchmarks/mario_frame_skip.md`):
#    trained on frames 36 apart and read on the agent's, the model predicts a jump six
#    times too large and predicts a random policy's play better than the expert's (the
#    benchmark's 2-norm over the frame, 42 times the per-pixel $‖e‖$ of deviation 4: 2.08 against
#    2.72); trained on frames 6 apart, the expert's better (1.03 against 1.13). 8 epochs
#    of the 3,858 transitions that spacing gives are as many samples as the paper's 50
#    epochs of the 636 at 36. The `paper` profile keeps 36 and 50.
# 4. **$‖e‖$ is the per-pixel RMS error**, $‖s_{t+1} − h(s_t)‖_2 / 42$. With ζ = 0.025 the
#    paper's norm cannot be the plain 2-norm of a 42×42 frame in [0, 1] units (standing
#    still costs about 0.5 on that scale); per pixel it is about the paper's number.
# 5. **ζ is calibrated, not copied.** §4.4 takes ζ = 0.025 as "the reward value obtained
#    by just staying fixed at the initial position"; we compute the same thing on our
#    model: the mean error of `zeta_steps` steps of NOOP at the start (the value is printed
#    below). Standing still then earns about 0.
# 6. **The curves are training episodes**, as A3C curves are drawn: every
#    `eval_every_steps` steps, the mean over the episodes that ended since the last
#    point of the farthest x Mario reached in each (an episode still running counts at
#    its farthest x so far when none ended). The score maps a random policy's farthest x
#    to 0 and the videos' (the flag, x = 3161) to 1.
# 7. **Episodes last at most `episode_steps` agent steps** (the config table); Mario's death or
#    the flag end them earlier. The paper gives no limit.
# 8. **The budget is a small share of the paper's, and not the same for every
#    reward**: the rewards the two claims compare (3D-CNN, naïve 3D-CNN, curiosity)
#    train for `claim_agent_steps`, the others (distance, score, zero) for the smaller
#    `agent_steps`, so that the claims get the larger share of what this machine can
#    give; the findings below state both against the paper's. The table after this list
#    gives every field in which this profile departs from the `paper` profile (whose
#    agent steps per curve are the paper's: footnote 14 says 3.0M steps reach x ≈
#    600-700 with the distance reward); the {ref}`cost table <cost-table>` gives what the `paper`
#    profile costs here.
# 9. **Curiosity is ours**, written to Pathak et al.'s published sizes (`rse.curiosity`):
#    its forward and inverse models train online, one Adam step every `update_every` steps of all
#    envs, and its reward alone (η = 0.01) trains the agent, as in their "no extrinsic
#    reward" runs.
# 10. **Seeds** (`book_seeds`; the scoreboard says how many): figures show each seed,
#     the mean and a 95% t-band over seeds; the claims use the 95% t-interval of
#     the paired differences.
# 11. **The 3D-CNN is residual**: it predicts the next frame as the last input frame
#     plus a change, where the paper's "final layer" reconstructs the image outright.
#     Measured both ways by the reward check (`benchmarks/predictor_form_mario.py`,
#     results in {ref}`mario-3d-cnn`): the paper's direct form, at our frame
#     spacing or at the paper's settings (the paper's frames 36 apart, 50 epochs,
#     batch 8), predicts the held-out games no better than a random policy's play and
#     pays them with eq. 28 no more than standing still; with the residual form eq. 28
#     pays the held-out games first (eq. 27 fails the check in either form). So the
#     residual form stays, unlike on the other pages, where the paper's form won.
# 12. **The 3D-CNN's reward is computed in bfloat16** (`model_inference_dtype`): its
#     convolutions take bfloat16 inputs and accumulate in float32 (the weights and their
#     training stay float32), several times faster on the CPU of the first runs (AMX),
#     where the 3D-CNN's forward pass was half the cost of a run. Measured against float32 on
#     the reward check's transitions (`benchmarks/reward_precision_mario.py`, its table
#     in {ref}`mario-bfloat16`): ζ and the mean errors agree to the precision the
#     check reports, and eq. 28 pays the same held-out expert transitions. On a CPU
#     without bfloat16 kernels (AVX2 only: torch's fallback is far slower than float32,
#     the benchmark's table) `predict` emulates them in float32, rounding each
#     convolution's input, weights and output to bfloat16
#     (`rse.models.base.emulated_bfloat16`): the runs trained from 2026-12-17 on (their
#     provenance's `cpu`) computed it so, at float32's speed, the earlier ones natively.
#     On 20 windows the emulation gives native autocast's outputs to within bfloat16
#     roundings, far closer than float32 (`benchmarks/bfloat16_emulation.py`, its table
#     in {ref}`mario-bfloat16`).
# 13. **The claims as §4.4 words them.** The 3D-CNN (28) "learns relatively faster as
#     compared to the curiosity-based agent" is tested on the first third of training
#     (the `early` window). The naïve reward (27) "converged to a solution of remaining
#     fixed at the initial state" is tested on the naïve agents' own positions: the
#     share of each seed's late training episodes that never pass x = `stuck_below`.
#     The paper compares no final distances, so neither does
#     this page. The margin of "not reproduced" is Mario's own, smaller than the other
#     pages' (the findings' **Margin** line gives it in px, with its reason).

# %% [markdown]
# **Scale of this profile**: every field where it departs from the `paper` profile.

# %% tags=["hide-input"]
display(Markdown(page.scale_table()))

# %% tags=["hide-input"]
display(Markdown(page.config_table()))

# %% [markdown]
# ## The game
#
# The screen as `render()` draws it after a few agent steps running right, and the
# observation the agent gets at the same moment: the last four 42×42 frames, oldest
# first.

# %% tags=["hide-input"]
env = gym.make(config.env_id, render_mode="rgb_array")
obs, info = env.reset(seed=0)
for _ in range(14):  # right + B: the screen scrolls; a 17th step meets the first goomba
    obs, *_ = env.step(9)
fig, axes = plt.subplots(1, 5, figsize=(12, 2.8), gridspec_kw={"width_ratios": [1.3, 1, 1, 1, 1]})
axes[0].imshow(env.render())
axes[0].set(xticks=[], yticks=[], title="screen (256×240)")
for k, ax in enumerate(axes[1:]):
    ax.imshow(obs[k], cmap="gray", vmin=0, vmax=255)
    ax.set(xticks=[], yticks=[], title=f"frame t−{3 - k}")
env.close()
page.caption(fig, [])
page.save(fig, "frames.png")
plt.show()

# %% [markdown]
# ## The gameplay videos
#
# The runner plays from seed `demo_seed` on; the first `demo_episodes` games that reach
# the flag are kept as mp4 files, and the demonstrations are read back from them: every
# `video_frame_skip`-th frame, gray 42×42, in stacks of four.

# %% tags=["hide-input"]
handle = pipeline.ensure_expert(config, store)  # the expert and its stored result
videos, expert_result = handle.policy, handle.result
demos = pipeline.ensure_demos(config, store, videos)
games = expert_result["games"]
print(
    f"{len(videos)} videos (runner seeds {expert_result['seeds']}), "
    f"{sum(g['frames'] for g in games):,} frames, all at the flag (x = "
    f"{expert_result['expert_x_pos']:.0f}); a random policy reaches x = "
    f"{expert_result['random_x_pos']:.0f}"
)
page.describe_demos(demos)  # and, for a re-recording, what it is

# %% tags=["hide-input"]
states = demos.states[0]
shown = np.linspace(0, len(states) - 1, 8).astype(int)
fig, axes = plt.subplots(1, 8, figsize=(12, 1.9))
for ax, t in zip(axes, shown):
    ax.imshow(states[t, -1], cmap="gray", vmin=0, vmax=255)
    ax.set(xticks=[], yticks=[], title=f"state {t}")
fig.suptitle(f"the first video's demonstrations, newest frame of each state ({videos[0].name})")
page.caption(fig, ["expert"])
page.save(fig, "demonstrations.png")
plt.show()

# %% [markdown]
# ## The reward model
#
# The 3D-CNN's training loss (squared error of the next frame, in [0, 1] units, summed
# over its 1764 pixels).

# %% tags=["hide-input"]
models = page.state_models(demos)
model = models["cnn3d"]
zeta = store.result(model_key("cnn3d"))["zeta"]
print(f"ζ calibrated on standing still: {zeta:.4f} (the paper's: 0.025)")
page.loss_figure()

# %% [markdown]
# Predicted against true next frames on a game the model has not seen: the runner's
# next cleared game after the demonstrations', read from its video the same way.
# Each row: the newest input frame, the true next frame, the prediction, and the
# absolute error.

# %% tags=["hide-input"]
(held_out_video,), _ = pipeline.held_out_games(config, expert_result, 1, tempfile.mkdtemp())
held_out = demos_from_videos([held_out_video], frame_skip=config.video_frame_skip)
windows, nexts, _ = held_out.transitions(history=1)
picks = np.linspace(5, len(windows) - 5, 4).astype(int)
predicted = model.predict(windows[picks, -1]).reshape(-1, FRAME_SIZE, FRAME_SIZE)
frame_errors = [np.abs(nexts[t, -1] / 255.0 - p) for t, p in zip(picks, predicted)]
top = max(float(e.max()) for e in frame_errors)  # the error panels' white: the largest shown
fig, axes = plt.subplots(len(picks), 4, figsize=(7, 1.9 * len(picks)))
for row, (t, p) in enumerate(zip(picks, predicted)):
    images = [windows[t, -1, -1] / 255.0, nexts[t, -1] / 255.0, p, frame_errors[row]]
    titles = ["input (newest)", "true next", "predicted", f"|error| (white: {top:.2f})"]
    for col, (ax, image, title) in enumerate(zip(axes[row], images, titles)):
        ax.imshow(image, cmap="gray", vmin=0, vmax=top if col == 3 else 1)
        ax.set(xticks=[], yticks=[], title=f"{title}" if row == 0 else "")
    axes[row, 0].set_ylabel(f"state {t}", fontsize=8)
page.caption(fig, [model_key("cnn3d")])
page.save(fig, "predicted_frames.png")
plt.show()

# %% [markdown]
# The model's error (per-pixel RMS, the $‖e‖$ of eq. 27-28 here) on the held-out game at
# the model's frame spacing and at the agent's (every 6th frame), on a random policy's
# first steps from the start (`steps` of `play` below), on standing still at the start
# (what ζ is), and on running right without jumping; and, for scale, the error of no
# model at all (the last frame as the prediction) on the held-out game. The thresholded
# reward pays only transitions with an error below ζ.

# %% tags=["hide-input"]
rng = np.random.default_rng(0)


def play(policy, steps: int = 300) -> np.ndarray:
    """Errors of the agent's own transitions (frames 6 apart) under ``policy``."""
    env = gym.make(config.env_id)
    before, after = play_transitions(env, lambda _: policy(), steps, seed=0)
    env.close()
    return model.prediction_error(before[:, None], None, after)


def error_of(demos_) -> np.ndarray:
    w, n, _ = demos_.transitions(history=1)
    return model.prediction_error(w, None, n)


still = standing_still(config.zeta_steps)
errors = {
    f"held-out game, frames {config.video_frame_skip} apart": error_of(held_out),
    "the same, copying the last frame (no model)": np.linalg.norm(
        (nexts[:, -1] - windows[:, 0, -1].astype(np.float32)) / 255.0, axis=(1, 2)
    ),
}
if config.video_frame_skip != 6:
    errors["held-out game, frames 6 apart (the agent's)"] = error_of(
        demos_from_videos([held_out_video], frame_skip=6)
    )
errors |= {
    "random policy": play(lambda: int(rng.integers(0, 14))),
    "standing still (NOOP) at the start": model.prediction_error(still[:-1, None], None, still[1:]),
    "running right (right + B)": play(lambda: 9),
}
display(Markdown(error_table(errors, scale=config.error_scale, zeta=zeta)))

# %% [markdown]
# **The reward check**, computed by the pipeline before any agent trains, as on every
# page: each estimated reward per step on the runner's held-out games (read from their
# videos at the agent's frame spacing), on their moving phase, on a uniformly random
# policy and on standing still, mean [95% bootstrap interval] over episodes. Its random
# policy plays whole episodes (up to `episode_steps`), most of them pressed against the
# first pipe, where the screen barely changes: those transitions are easier to predict
# than the first steps of the table above, so random play is predicted better here
# than there.

# %% tags=["hide-input"]
check = page.reward_check(videos)
display(Markdown(page.reward_check_table(check)))

# %% [markdown]
# ## The agents
#
# A2C on each of the six rewards; the curve of each run is the farthest x of its own
# training episodes.

# %% tags=["hide-input"]
curves = page.train(jobs)

# %% [markdown]
# **Fig. 7**: distance travelled (Mario's farthest x per training episode) against agent
# steps (each six frames); one panel per estimated reward, each with the hand-designed
# rewards and the model-free baselines (zero, distance, score, curiosity) dashed behind
# it, sharing axes; the estimated reward's seeds thin, every curve's mean and 95%
# t-band over seeds; dotted: a random policy's and the expert's level. Mario
# starts at x = 40; the first pipe is at about x = 450. The paper's footnote 14 (the
# distance reward's x after the paper's 3.0M steps) is not drawn: our curves stop far
# short of that budget, and the caption gives its value. The rewards no claim compares
# (zero, distance, score) stop at `agent_steps`, the claims' at `claim_agent_steps`.

# %% tags=["hide-input"]
fig = page.score_figure("Super Mario Bros 1-1 (Fig. 7)", key=config.measure)
page.save(fig, "fig7_distance.png")
plt.show()

# %% [markdown]
# **Final scores** of every curve, ablations included: each seed, the mean and its 95%
# t-interval over seeds, against what the paper's text says of each curve of Fig. 7
# (grey; `rse/report/paper_reference.toml` says how that was read).

# %% tags=["hide-input"]
fig = page.forest_figure(config.measure)
page.save(fig, "final_scores.png")
plt.show()

# %% tags=["hide-input"]
headline = page.report()

# %% [markdown]
# Did the naïve reward (27) settle on standing still? The last third of each run's
# training episodes: their mean farthest x, the share that never got past x = 100, and
# their mean length in agent steps.

# %% tags=["hide-input"]
display(Markdown(page.episode_table()))

# %% [markdown]
# ## What reproduced and what did not
#
# Generated from the store each time this page runs (`page.findings()`): the budget, the
# level the distance reward reached (this book counts the task learned when the 95%
# interval of its normalized final score is above a random policy's), and each claim's
# verdict by {ref}`the verdict rule <verdict-rule>`.

# %% tags=["hide-input"]
display(Markdown(page.findings()))

# %% [markdown]
# **What the reward model does**, in the tables above (they do not depend on the
# agents): the 3D-CNN predicts the next frame of a game it has not seen better than
# copying the last frame, and a game played forward far better than backward (a test
# checks it). But it predicts standing still at the start better still (that error is
# ζ), a random policy's first steps about as well as the expert's, and its whole
# episodes (stuck at the first pipe) better. So the naïve reward (27) pays every kind
# of play about the same, the expert's least and standing still the most (the reward
# check's "no"), and the thresholded reward (28) pays only the few transitions predicted
# better than standing still: it ranks the expert first, but an agent on it learns from
# a reward that is zero almost everywhere, as the zero reward's agent does. Whether the
# naïve reward's agents settled on standing still is in the episode table above (its
# "share ≤" column).

# %% [markdown]
# ## Your own gameplay videos
#
# ```
# python -m rse.recorders mario --episodes 3 --out my_mario.npz
# ```
#
# opens 1-1 in a window (arrows move, `z` jumps, `x` runs, `q` stops) and saves each
# game as `my_mario-<n>.mp4` and the demonstrations read back from the videos. Any
# ordinary gameplay video of 1-1 (the NES picture, 256×240, or a recording of it) goes
# the same way:
#
# ```python
# import gymnasium as gym
# import rse
# from rse.video import demos_from_videos
# demos = demos_from_videos(["my_mario-0.mp4", "my_mario-1.mp4"], frame_skip=6)
# model = rse.fit_state_model("cnn3d", demos, epochs=8)
# reward = rse.EstimatedReward(model, psi="relu", scale=1 / 42, offset=0.0124)  # ζ
# env = rse.EstimatedRewardWrapper(gym.make("rse/Mario-1-1-v0", reward="zero"), reward)
# ```
