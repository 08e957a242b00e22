"""``python -m rse``: run, fit, imitate, demos, status, plan (see each command's --help).

Run an experiment, fit a state model, imitate on your own env, record an experiment's
demonstrations, or list what a store holds.

Bad input prints one line, ``error: …``, and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path

from rse.errors import RseInputError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m rse", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="train every run of an experiment's figure")
    run.add_argument("experiment")
    run.add_argument("--profile", default="default")
    run.add_argument(
        "--seeds",
        default=None,
        help="a count N (seeds 0 … N-1) or a list: 3,4,5 (default: the book's)",
    )
    run.add_argument(
        "--rewards",
        default=None,
        help="train only these rewards' curves, a list: cnn3d,curiosity (default: all)",
    )
    run.add_argument("--results", type=Path, default=None, help="results store root")
    run.add_argument(
        "--jobs", type=int, default=1, help="local backend: agent runs in parallel processes"
    )
    run.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where agent runs train: local processes (default) or a Ray cluster",
    )
    run.add_argument(
        "--address",
        default=None,
        help="Ray backend: the cluster to join, host:port or auto (default: start a local one)",
    )
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override one config field (its own store, by the config's hash); repeatable; "
        "e.g. --set agent_episodes=100 --set ddpg.learning_rate=1e-4",
    )
    run.add_argument(
        "--learner",
        choices=("batched", "sb3"),
        default=None,
        help="DDPG experiments: K agents per process (default) or one SB3 DDPG per run",
    )

    fit = sub.add_parser("fit", help="fit a state model to a demonstrations file")
    fit.add_argument("kind")
    fit.add_argument("--demos", type=Path, required=True)
    fit.add_argument("--out", type=Path, required=True, help="model file to write (.pt)")
    fit.add_argument("--env", default=None, help="check the states against this env id's")
    fit.add_argument("--state-size", type=int, default=None, help="the env's state size")
    fit.add_argument("--use-action", action="store_true", help="GM on [state, action] (eq. 11)")
    fit.add_argument("--epochs", type=int, default=None)
    fit.add_argument("--batch-size", type=int, default=None)
    fit.add_argument("--seed", type=int, default=0)

    imitate = sub.add_parser(
        "imitate", help="from demonstrations of your own env to an agent trained on their reward"
    )
    imitate.add_argument(
        "env_id", help="a gymnasium id with a Box observation, or MODULE:ID (an env of yours)"
    )
    imitate.add_argument(
        "--import",
        dest="imports",
        action="append",
        metavar="MODULE",
        help="import this module first (one that registers your env's id); repeatable",
    )
    imitate.add_argument(
        "--demos", required=True, help="a Demos .npz, or minari:ID (a Minari dataset here)"
    )
    imitate.add_argument("--results", type=Path, required=True, help="the folder to write")
    imitate.add_argument(
        "--model",
        default="ns",
        help="gm, ns, lstm (the paper's), gaifo, bco, or a control: env, zero (default ns)",
    )
    imitate.add_argument("--model-file", type=Path, default=None, help="a fitted model (.pt)")
    imitate.add_argument(
        "--agent", default="auto", help="ddpg, td3, sac, dqn, a2c, ppo, batched_ddpg or auto"
    )
    imitate.add_argument("--steps", type=int, default=20_000)
    imitate.add_argument("--seed", type=int, default=0)
    imitate.add_argument("--psi", default="tanh")
    imitate.add_argument("--scale", type=float, default=None, help="default: calibrated")
    imitate.add_argument(
        "--scale-rule",
        default=None,
        help="the calibration's transitions: random (a random policy's, the default) or "
        "expert (the held-out demonstrations')",
    )
    imitate.add_argument("--evaluations", type=int, default=10)
    imitate.add_argument("--eval-episodes", type=int, default=5)
    imitate.add_argument("--flatten", action="store_true", help="flatten Dict observations")
    imitate.add_argument(
        "--shift", type=float, default=0.0, help="a constant added to every step's reward"
    )
    imitate.add_argument(
        "--absorbing",
        choices=("worst", "best"),
        default=None,
        help="at a termination, an absorbing state paying ψ's worst or best value",
    )
    imitate.add_argument(
        "--tensorboard", type=Path, default=None, help="a folder for TensorBoard logs"
    )
    imitate.add_argument(
        "--net-arch", type=int, nargs="+", default=None, help="the agent's hidden layers"
    )
    imitate.add_argument(
        "--agent-kwargs",
        default=None,
        metavar="JSON",
        help="keyword arguments of the stable-baselines3 agent, a JSON object: "
        '\'{"learning_rate": 3e-4, "learning_starts": 1000, "verbose": 1}\'',
    )

    demos = sub.add_parser("demos", help="record an experiment's expert demonstrations")
    demos.add_argument("experiment")
    demos.add_argument("--profile", default="default")
    demos.add_argument("--results", type=Path, default=None)
    demos.add_argument("--out", type=Path, default=None, help="also copy the .npz here")

    status = sub.add_parser("status", help="which runs are done, running, interrupted, pending")
    status.add_argument("experiment", nargs="?", default=None)
    status.add_argument("--profile", default="default")
    status.add_argument("--seeds", default=None, help="as for run")
    status.add_argument("--results", type=Path, default=None)
    status.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE", help="as for run"
    )

    plan = sub.add_parser(
        "plan", help="the seed plan of an experiment's inconclusive claims (written once)"
    )
    plan.add_argument("experiment")
    plan.add_argument("--profile", default="default")
    plan.add_argument("--budget", type=float, required=True, help="core-hours it may add")
    plan.add_argument("--results", type=Path, default=None)
    plan.add_argument("--out", type=Path, default=None, help="folder (default: data/plans)")

    verify = sub.add_parser(
        "verify", help="retrain a stored run as it was trained and compare it bitwise"
    )
    verify.add_argument("experiment")
    verify.add_argument("run", nargs="?", default=None, help="e.g. gm/seed-0")
    verify.add_argument("--all", action="store_true", help="every stored run of the store")
    verify.add_argument("--profile", default="default")
    verify.add_argument("--results", type=Path, default=None)
    verify.add_argument("--scratch", type=Path, default=None, help="default: a temporary folder")
    verify.add_argument(
        "--code", default="recorded", help="recorded: the run's commit; current: this checkout"
    )
    verify.add_argument("--dry-run", action="store_true", help="say what it costs, train nothing")
    return p


def _cmd_verify(args: argparse.Namespace) -> int:
    import tempfile

    from rse import pipeline
    from rse.configs import make_config
    from rse.verify import batches, cost_s, report_lines, verify_batch

    if (args.run is None) == (not args.all):
        raise RseInputError("give one run (e.g. gm/seed-0) or --all")
    config = make_config(args.experiment, args.profile)
    store = pipeline.store_for(config, args.profile, args.results or pipeline.DEFAULT_RESULTS)
    if args.run:
        names = [args.run]
    else:
        names = sorted(p.relative_to(store.dir).as_posix() for p in store.dir.glob("*/seed-*"))
    names = [n for n in names if store.is_done(n)]
    if args.run and not names:
        raise RseInputError(f"{store.path(args.run)}: {store.problem(args.run)}")
    todo = batches(store, names)
    total = sum(cost_s(store, b) for b in todo)
    from rse.store import shown_path

    print(
        f"store {shown_path(store.dir)}: {len(todo)} batch(es) of {sum(map(len, todo))} "
        "runs to retrain, "
        f"about {total / 3600:.2f} h at their recorded wall times"
    )
    if args.dry_run:
        return 0
    scratch = args.scratch or Path(tempfile.mkdtemp(prefix="rse-verify-"))
    same = True
    for batch in todo:
        results = verify_batch(config, args.profile, store, batch, scratch, args.code)
        for line in report_lines(results):
            print(line)
        same &= all(r.same for r in results)
    return 0 if same else 1


def _cmd_plan(args: argparse.Namespace) -> None:
    from rse import pipeline
    from rse.configs import make_config
    from rse.report.plan import PLANS, seed_plan, write_plan
    from rse.store import git_commit

    if not 0 <= args.budget < math.inf:
        raise RseInputError(f"--budget must be finite core-hours ≥ 0, got {args.budget}")
    config = make_config(args.experiment, args.profile)
    store = pipeline.store_for(config, args.profile, args.results or pipeline.DEFAULT_RESULTS)
    plan = seed_plan(config, store, range(config.book_seeds), args.budget)
    plan |= {"profile": args.profile, "planned_at_commit": git_commit()}
    path = write_plan(plan, args.out or PLANS)
    for c in plan["claims"]:
        k = c["planned_seeds"]
        print(f"  {c['claim']}: " + (f"{k} seeds" if k else f"not extended ({c['why_not']})"))
    print(f"wrote {path}: {plan['cost_core_h']:.2f} core-h of runs; commit it before they train")


def _cmd_run(args: argparse.Namespace) -> None:
    from rse import pipeline
    from rse.configs import make_config, parse_overrides, seed_list

    overrides = parse_overrides(args.experiment, args.profile, args.set)
    if args.learner is not None:
        overrides["learner"] = args.learner
    config = make_config(args.experiment, args.profile, **overrides)
    seeds = seed_list(config.book_seeds if args.seeds is None else args.seeds)
    if args.jobs < 1:
        raise RseInputError("--jobs must be at least 1")
    if args.address is not None and args.backend != "ray":
        raise RseInputError("--address is for --backend ray")
    rewards = None if args.rewards is None else [r for r in args.rewards.split(",") if r]
    if rewards == []:
        raise RseInputError(f"--rewards {args.rewards!r}: names no reward (a list: dense,gm)")
    pipeline.run_experiment(
        config,
        args.profile,
        seeds,
        args.results or pipeline.DEFAULT_RESULTS,
        jobs=args.jobs,
        progress=sys.stderr.isatty(),  # no progress bars in a log file
        backend=args.backend,
        address=args.address,
        rewards=rewards,
    )


def _cmd_fit(args: argparse.Namespace) -> None:
    from rse.demos import Demos
    from rse.models import fit_state_model
    from rse.pipeline import check_writable

    if args.out.is_dir():
        raise RseInputError(f"--out {args.out}: is a directory; give the model file's path")
    check_writable(args.out.parent, "--out")
    if not 0 <= args.seed < 2**32:
        raise RseInputError(f"--seed must be from 0 to 2**32 - 1, got {args.seed}")
    shape = None if args.state_size is None else (args.state_size,)
    if args.env is not None:
        import gymnasium as gym

        import rse  # noqa: F401  (registers the ids)

        if args.env not in gym.registry:
            raise RseInputError(f"unknown environment id {args.env!r}")
        shape = gym.spec(args.env).make().observation_space.shape
    demos = Demos.load(args.demos, state_shape=shape)
    hyper = {"use_action": True} if args.use_action else {}
    if args.epochs is not None:
        hyper["epochs"] = args.epochs
    if args.batch_size is not None:
        hyper["batch_size"] = args.batch_size
    model = fit_state_model(args.kind, demos, seed=args.seed, progress=sys.stderr.isatty(), **hyper)
    model.save(args.out)
    print(f"wrote {args.out} (final loss {model.hyper['losses'][-1]:.4g})")


def _cmd_imitate(args: argparse.Namespace) -> None:
    from rse.agent_kwargs import parse_agent_kwargs
    from rse.own_task import imitate
    from rse.pipeline import check_writable

    agent_kwargs = None if args.agent_kwargs is None else parse_agent_kwargs(args.agent_kwargs)
    if args.results.is_file():
        raise RseInputError(f"--results {args.results}: is a file, not a folder")
    check_writable(args.results.parent)
    imitate(
        args.env_id,
        args.demos,
        results=args.results,
        model=args.model,
        agent=args.agent,
        steps=args.steps,
        seed=args.seed,
        psi=args.psi,
        scale=args.scale,
        scale_rule=args.scale_rule,
        model_file=args.model_file,
        evaluations=args.evaluations,
        eval_episodes=args.eval_episodes,
        flatten=args.flatten,
        shift=args.shift,
        absorbing=args.absorbing,
        tensorboard=args.tensorboard,
        imports=args.imports or (),
        net_arch=args.net_arch,
        agent_kwargs=agent_kwargs,
    )


def _cmd_demos(args: argparse.Namespace) -> None:
    import shutil

    from rse import pipeline
    from rse.configs import make_config

    config = make_config(args.experiment, args.profile)
    store = pipeline.store_for(config, args.profile, args.results or pipeline.DEFAULT_RESULTS)
    pipeline.check_writable(store.root)
    if args.out is not None:
        if args.out.is_dir():
            raise RseInputError(f"--out {args.out}: is a directory; give the file's path")
        pipeline.check_writable(args.out.parent, "--out")
    print(f"store {store.dir}")
    with store.lock():
        expert = pipeline.ensure_expert(config, store).policy
        demos = pipeline.ensure_demos(config, store, expert)
    print(f"{demos!r} in {store.demos_path}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(store.demos_path, args.out)


def _cmd_status(args: argparse.Namespace) -> None:
    from rse import pipeline
    from rse.configs import CONFIGS, make_config, parse_overrides, seed_list
    from rse.store_layout import LOCK_FILE

    if args.results is not None and args.results.exists() and not args.results.is_dir():
        raise RseInputError(f"--results {args.results}: is a file, not a results folder")
    names = [args.experiment] if args.experiment else list(CONFIGS)
    if args.set and not args.experiment:
        raise RseInputError("--set needs the experiment whose fields it sets")
    for name in names:
        config = make_config(name, args.profile, **parse_overrides(name, args.profile, args.set))
        store = pipeline.store_for(config, args.profile, args.results or pipeline.DEFAULT_RESULTS)
        seeds = seed_list(config.book_seeds if args.seeds is None else args.seeds)
        rows = store.status(pipeline.step_names(config, seeds))
        print(f"store {store.dir}")
        if store.locked_by_other():
            holder = (store.dir / LOCK_FILE).read_text().strip()
            print(f"  being written: {holder}")
        for r in rows:
            t = f"  {r.wall_time_s:8.1f} s" if r.wall_time_s is not None else ""
            if r.batch > 1:
                t += f" (a batch of {r.batch})"
            if r.checkpoint_steps is not None:
                t += f"  (resumes from its checkpoint at {r.checkpoint_steps:,} steps)"
            if r.problem is not None:
                t += f"  ({r.problem}: redone by the next run)"
            print(f"  {r.state:12s} {r.name}{t}")
        done = sum(r.state == "done" for r in rows)
        print(f"  {done}/{len(rows)} done")


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, SLURM, systemd), raised like Ctrl-C so that the same
    cleanup runs: unfinished runs' temporary folders removed, workers stopped."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        commands = {
            "run": _cmd_run,
            "fit": _cmd_fit,
            "imitate": _cmd_imitate,
            "demos": _cmd_demos,
            "status": _cmd_status,
            "plan": _cmd_plan,
            "verify": _cmd_verify,
        }
        rc = commands[args.command](args)
    except RseInputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk, a folder that became unwritable: one line
        where = f"{e.filename}: " if e.filename else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(
            "interrupted: finished runs are kept, the current one is redone next time",
            file=sys.stderr,
        )
        return 143 if isinstance(e, Terminated) else 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return rc or 0
