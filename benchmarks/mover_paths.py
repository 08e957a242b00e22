"""Where the mover's DDPG agents go: eq. 18 (dense) against the target-only reward.

The dense baseline of §4.2 levels off at about 0.6 of the guide on our measure (the mean
distance to the target over an episode) however long it trains. Eq. 18,
``−‖p − p_tgt‖ + ‖p − p_obs‖``, is at most ``‖p_tgt − p_obs‖``, reached on the whole ray
from the obstacle through the target and beyond (``tests/test_mover.py``): an agent that
runs past the target, away from the obstacle, loses nothing. This trains one agent on
each reward (``dense`` and the ``dense_target`` ablation, seed 0, the `default` profile's
budget, batched together: their curves are not the store's, which were batched with other
runs), keeps the actors, and prints per evaluation episode the closest approach to the
target (and its step), the final distance, the final position along and across the ray
from the obstacle through the target (positive along: behind the target), whether it ends
at the arena's wall, and the episode's eq. 18 return; the guide's for reference. Writes
``benchmarks/mover_paths.md``. About 10-15 minutes of one core:

    python benchmarks/mover_paths.py
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import torch

from rse import pipeline
from rse.configs import make_config
from rse.envs.mover import ARENA
from rse.rewards import normalized_score
from rse.scripted_experts import MoverGuide

REWARDS = ("dense", "dense_target")


def paths(env, act, seeds, reset=None) -> list[dict[str, float]]:
    """One evaluation episode per seed with the deterministic ``act`` ``(12,) → (2,)``."""
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        if reset is not None:
            reset()
        target, obstacle = obs[4:6].astype(float), obs[6:8].astype(float)
        ray = (target - obstacle) / np.linalg.norm(target - obstacle)
        dist, ret, p = [], 0.0, obs[0:2]
        for _ in range(env.spec.max_episode_steps):
            obs, reward, _, _, info = env.step(act(obs))  # the evaluation env: eq. 18
            p = obs[0:2].astype(float)
            dist.append(info["distance"])
            ret += reward
        off = p - target
        out.append(
            {
                "seed": int(seed),
                "closest": min(dist),
                "at_step": int(np.argmin(dist)) + 1,
                "final": dist[-1],
                "mean": float(np.mean(dist)),
                "along": float(off @ ray),
                "across": float(abs(off[0] * ray[1] - off[1] * ray[0])),
                "wall": bool(np.abs(p).max() >= ARENA - 1e-6),
                "return18": ret,
            }
        )
    return out


def main() -> None:
    torch.set_num_threads(1)
    commit = subprocess.run(  # the code that trains, read before it does
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    config = make_config("mover", "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    refs = store.result("expert")
    variants = {v.name: v for v in config.variants}
    runs = [(variants[name], 0) for name in REWARDS]
    start = time.perf_counter()
    agent, _ = pipeline.train_ddpg_agents(
        config, store, runs, config.agent_steps_of("dense"), progress=False
    )
    wall = time.perf_counter() - start
    env = pipeline.make_env(config)
    rows = {}
    for k, name in enumerate(REWARDS):
        act = lambda o, k=k: agent.predict(np.repeat(np.asarray(o)[None], len(runs), 0))[k]  # noqa: E731
        rows[name] = paths(env, act, config.eval_seeds)
    guide = MoverGuide(seed=0, pause_rate=config.guide_pause_rate)
    rows["guide"] = paths(env, lambda o: guide(o), config.eval_seeds, reset=lambda: guide.reset(1))
    lines = [
        "# Where the mover's agents go (`python benchmarks/mover_paths.py`)",
        "",
        f"Commit `{commit}`, profile `default` "
        f"({config.agent_steps_of('dense'):,} agent steps per agent), seed 0 of each "
        f"reward trained together in {wall:.0f} s (retrained here, not the store's seed-0 "
        "runs: another batch rounds differently, so their scores differ); the "
        f"{len(config.eval_seeds)} evaluation episodes of the store's curves. Distances in "
        f"arena units (the arena is [−{ARENA:g}, {ARENA:g}]², the target counts as reached "
        "within 0.05); *along* and *across*: the final position relative to the target, on "
        "the ray from the obstacle "
        "through the target (along > 0: behind the target, away from the obstacle); "
        "score: the mean distance normalized as the curves are (random policy 0, guide 1).",
        "",
        "| policy | episode (reset seed) | closest (step) | final | mean | along | across "
        "| at the wall | eq. 18 return |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, per in rows.items():
        for r in per:
            lines.append(
                f"| {name} | {r['seed']} | {r['closest']:.3f} ({r['at_step']}) | "
                f"{r['final']:.3f} | {r['mean']:.3f} | {r['along']:+.3f} | "
                f"{r['across']:.3f} | {'yes' if r['wall'] else 'no'} | {r['return18']:.1f} |"
            )
    lines += [
        "",
        "| policy | score | mean final distance | ends at the wall | mean eq. 18 return |",
        "|---|---|---|---|---|",
    ]
    for name, per in rows.items():
        mean = np.mean([r["mean"] for r in per])
        score = normalized_score(mean, refs["random_distance"], refs["expert_distance"])
        lines.append(
            f"| {name} | {score:.2f} | {np.mean([r['final'] for r in per]):.3f} | "
            f"{sum(r['wall'] for r in per)} of {len(per)} | "
            f"{np.mean([r['return18'] for r in per]):.1f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    Path(__file__).with_name("mover_paths.md").write_text(text)


if __name__ == "__main__":
    main()
