"""τ^2k, the expert's demonstrations: recorded once, committed with their checksum,
regenerated and checked where the file is missing, and re-recorded only as documented."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

from rse.atomic_write import write_json
from rse.configs import ExperimentConfig
from rse.demos import Demos
from rse.errors import RseInputError
from rse.pipeline.context import state_shape
from rse.pipeline.expert_policy import expert_for
from rse.store import ResultsStore, cpu_description, provenance
from rse.store_checks import archive_problem
from rse.store_layout import DEMOS, DEMOS_FILE, RE_RECORDED_FILE


def ensure_demos(
    config: ExperimentConfig, store: ResultsStore, expert, progress: bool = True
) -> Demos:
    """τ^2k: the expert's ``demo_episodes`` episodes. The ``.npz`` is committed with its
    checksum; a missing or damaged one is regenerated from the committed expert, and a
    file (read or regenerated) whose checksum is neither the recorded one nor that of a documented
    re-recording (:func:`re_record_demos`) is an error."""
    name = DEMOS
    path = store.demos_path
    damaged = path.exists() and archive_problem(path)
    if damaged and store.path(name).is_dir():  # as if missing: regenerated and checked
        print(f"warning: {path}: {damaged}; regenerating it from the expert")
        path.unlink()
    if store.is_done(name):
        accepted = accepted_demo_checksums(store)
        if path.is_file():
            demos = Demos.load(path, state_shape=state_shape(config))
            _check_recorded(demos, accepted, path, store)
        else:  # regenerate; keep the file only if it matches (or is accepted)
            demos = generate_demos(config, expert, progress)
            _check_recorded(demos, accepted, path, store)
            demos.save(path)
        return demos
    with store.writing(name) as tmp:
        demos = generate_demos(config, expert, progress)
        demos.save(tmp / DEMOS_FILE)
        store.finish(
            tmp,
            {
                "checksum": demos.checksum(),
                "n_episodes": demos.n_episodes,
                "n_transitions": demos.n_transitions,
            },
        )
    return Demos.load(store.demos_path, state_shape=state_shape(config))


def generate_demos(config: ExperimentConfig, expert, progress: bool = True) -> Demos:
    """The expert's ``demo_episodes`` episodes from seed ``demo_seed`` on (or its videos'
    frames), made anew (:meth:`rse.pipeline.expert_policy.Expert.demonstrations`): what
    :func:`ensure_demos` stores and checks."""
    return expert_for(config).demonstrations(config, expert, progress)


def accepted_demo_checksums(store: ResultsStore) -> list[str]:
    """The recorded checksum, then a documented re-recording's (if any)."""
    accepted = [store.result(DEMOS)["checksum"]]
    note = store.path(DEMOS) / RE_RECORDED_FILE
    if note.is_file():
        accepted.append(json.loads(note.read_text())["checksum"])
    return accepted


def _check_recorded(demos: Demos, accepted: list[str], path: Path, store: ResultsStore) -> None:
    """A regenerated (or replaced) demonstrations file must match an accepted sha256."""
    if demos.checksum() in accepted:
        return
    recorded_on = store.provenance(DEMOS).get("cpu", "an unrecorded processor")
    message = (
        f"{path}: the demonstrations differ from the recorded ones (sha256 {accepted[0][:12]}…, "
        f"recorded on {recorded_on}; now {demos.checksum()[:12]}… on {cpu_description()}): "
        "the expert, the simulator or the floating-point hardware differs"
    )
    if os.environ.get("RSE_ACCEPT_DEMOS") != "1":
        raise RuntimeError(
            message + "; set RSE_ACCEPT_DEMOS=1 to use them anyway (the stored models and runs "
            "were trained on the recorded ones)"
        )
    warnings.warn(message + "; using them (RSE_ACCEPT_DEMOS=1)", stacklevel=3)


def re_record_demos(store: ResultsStore, demos: Demos, why: str) -> None:
    """Keep ``demos``, a regeneration (:func:`generate_demos`) of a recording that is
    lost and cannot be made again bitwise (another processor's floating point), beside a
    ``re_recorded.json`` that says so: its checksum, where and when it was made, and
    ``why``. The step's ``result.json`` is left as recorded: it names the recording that
    the store's models, checks and runs were made from. :func:`demos_note` is the
    sentence a page shows.

    A regeneration that matches the recording is simply kept, with no note.

    Raises:
        RseInputError: the demonstrations step is not stored, or the regeneration has
            other episodes or lengths (not the same demonstrations).
    """
    if not store.is_done(DEMOS):
        raise RseInputError(f"{store.path(DEMOS)}: no recorded demonstrations to re-record")
    recorded = store.result(DEMOS)
    if demos.checksum() == recorded["checksum"]:
        demos.save(store.demos_path)
        return
    if (demos.n_episodes, demos.n_transitions) != (
        recorded["n_episodes"],
        recorded["n_transitions"],
    ):
        raise RseInputError(
            f"{store.demos_path}: the regeneration has {demos.n_episodes} episodes and "
            f"{demos.n_transitions} transitions, the recording {recorded['n_episodes']} and "
            f"{recorded['n_transitions']}: not the same demonstrations"
        )
    demos.save(store.demos_path)
    write_json(
        store.path(DEMOS) / RE_RECORDED_FILE,
        {
            "checksum": demos.checksum(),
            "recorded_checksum": recorded["checksum"],
            "why": why,
            **{k: v for k, v in provenance(0.0).items() if k != "wall_time_s"},
        },
    )


def demos_note(store: ResultsStore) -> str:
    """One sentence for a page: empty when the committed demonstrations are the
    recording itself; else what :func:`re_record_demos` wrote."""
    note = store.path(DEMOS) / RE_RECORDED_FILE
    if not note.is_file():
        return ""
    re = json.loads(note.read_text())
    first = store.provenance(DEMOS)
    return (
        f"These demonstrations are a re-recording (sha256 {re['checksum'][:12]}…, "
        f"{re['finished_utc'][:10]}, {re['cpu']}): the recording this store's state models, "
        f"reward checks and agents were made from (sha256 {re['recorded_checksum'][:12]}…, "
        f"{first['finished_utc'][:10]}) was not kept, and {re['why']}. Same seeds, "
        f"{store.result(DEMOS)['n_episodes']:,} episodes and "
        f"{store.result(DEMOS)['n_transitions']:,} transitions."
    )
