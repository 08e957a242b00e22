"""Whether a step's files are what a finished step holds (the results store's contract,
:mod:`rse.store`): its JSON files are objects with finite numbers only
(:func:`json_object`), a run's result holds curves of numbers of one length
(:func:`result_problem`), and the archives it keeps beside them (a state model's weights,
a trained expert's actor, the demonstrations) pass their CRCs (:func:`artefact_problem`).
Each check says what is wrong, or ``None``; :class:`rse.store.ResultsStore` calls a step
with a problem corrupt."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import Any

from rse.store_layout import ACTOR_FILE, DEMOS, DEMOS_FILE, EXPERT, MODEL_FILE, RESULT_FILE


class _NonFinite(Exception):
    pass


def _non_finite(constant: str) -> None:
    raise _NonFinite(constant)


def json_object(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(object, None)`` for a file holding a JSON object; ``(None, why not)`` else."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None, f"no {path.name}"
    except (OSError, UnicodeDecodeError) as e:
        return None, f"{path.name} unreadable ({e.__class__.__name__})"
    try:
        obj = json.loads(text, parse_constant=_non_finite)
    except _NonFinite as e:
        return None, f"{path.name} holds a non-finite number ({e})"
    except ValueError:
        return None, f"{path.name} is not valid JSON (truncated or empty?)"
    if not isinstance(obj, dict):
        return None, f"{path.name} is not a JSON object"
    return obj, None


def _real_numbers(values: Any) -> bool:
    return isinstance(values, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
    )


def result_problem(name: str, result: dict[str, Any]) -> str | None:
    """What is wrong with a run's result (``<variant>/seed-<k>``: ``score`` a list of
    numbers, and ``episode`` and ``timesteps``, where present, numbers of the same
    length), or ``None``. Other steps' results are free-form."""
    if not Path(name).name.startswith("seed-"):
        return None
    if not _real_numbers(result.get("score")):
        return f"{RESULT_FILE}: 'score' is not a list of numbers"
    for key in ("episode", "timesteps"):
        if key not in result:
            continue
        if not _real_numbers(result[key]) or not all(map(math.isfinite, result[key])):
            return f"{RESULT_FILE}: {key!r} is not a list of finite numbers"
        if len(result[key]) != len(result["score"]):
            return f"{RESULT_FILE}: {key!r} and 'score' differ in length"
    return None


#: the integrity of archives already read: (path, size, mtime, inode) → problem or None
_ARCHIVES: dict[tuple[str, int, int, int], str | None] = {}


def archive_problem(path: Path) -> str | None:
    """Why ``path``, a zip archive (``torch.save``'s format and ``.npz``), is damaged —
    missing, empty, truncated or failing a member's CRC — or ``None``. Cached per file
    version, so a store's status reads each archive once."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return f"no {path.name}"
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _ARCHIVES:
        try:
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
            _ARCHIVES[key] = None if bad is None else f"{path.name}: member {bad} damaged"
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            _ARCHIVES[key] = f"{path.name} damaged ({e.__class__.__name__})"
    return _ARCHIVES[key]


def artefact_problem(name: str, folder: Path, result: dict[str, Any]) -> str | None:
    """What is wrong with the file a finished step keeps beside its result: a state
    model's weights, a trained expert's actor, the demonstrations (which may be absent:
    :func:`rse.pipeline.ensure_demos` regenerates them from the expert and checks their
    checksum), or ``None``."""
    if name.startswith("models/"):
        return archive_problem(folder / MODEL_FILE)
    if name == EXPERT and "learner" in result:
        return archive_problem(folder / ACTOR_FILE)
    if name == DEMOS and (folder / DEMOS_FILE).exists():
        return archive_problem(folder / DEMOS_FILE)
    return None
