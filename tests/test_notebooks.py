"""Each notebook end to end at the smoke profile through papermill, then an nbval-lax
pass over the same (already populated) results store."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jupytext
import numpy as np
import papermill
import pytest

from rse.book import page_figures_missing, page_notebooks, saved_figures
from rse.configs import CONFIGS

ROOT = Path(__file__).resolve().parent.parent
PNG = b"\x89PNG\r\n\x1a\n"


def _discover() -> tuple[dict[str, str], dict[str, list[str]]]:
    """Every page ``notebooks/NN_*.py``: the experiment it opens (``Page.open("…")``) and
    the figures it saves (:func:`rse.book.saved_figures`), read from its source."""
    experiments, figures = {}, {}
    for path, experiment in page_notebooks(ROOT / "notebooks").items():
        experiments[path.stem] = experiment
        figures[path.stem] = saved_figures(path.read_text())
    return experiments, figures


NOTEBOOKS, FIGURES = _discover()


def test_every_experiment_has_a_page_and_every_page_is_paired():
    assert sorted(NOTEBOOKS.values()) == sorted(CONFIGS)
    assert all(FIGURES.values()), FIGURES
    for name in NOTEBOOKS:
        py = jupytext.read(ROOT / "notebooks" / f"{name}.py")
        ipynb = jupytext.read(ROOT / "notebooks" / f"{name}.ipynb")
        assert [c.source for c in py.cells] == [c.source for c in ipynb.cells], (
            f"notebooks/{name}.ipynb is out of sync: run jupytext --sync notebooks/{name}.py"
        )


# a notebook's tests in one xdist group (make test's --dist loadgroup): on one worker, so
# the module-scoped fixture executes each notebook once, not once per worker
@pytest.fixture(
    scope="module",
    params=[
        pytest.param(n, marks=pytest.mark.xdist_group(f"notebook-{n}")) for n in sorted(NOTEBOOKS)
    ],
)
def executed(request, tmp_path_factory):
    name = request.param
    tmp = tmp_path_factory.mktemp(name)
    src = tmp / f"{name}.ipynb"
    jupytext.write(jupytext.read(ROOT / "notebooks" / f"{name}.py"), src)
    params = {
        "profile": "smoke",
        "seeds": 2,
        "results_dir": str(tmp / "results"),
        "figures_dir": str(tmp / "figures"),
    }
    # a headless server's usual setting, which once made pages without figures
    saved, os.environ["MPLBACKEND"] = os.environ.get("MPLBACKEND"), "Agg"
    try:
        papermill.execute_notebook(
            str(src),
            str(tmp / "out.ipynb"),
            parameters=params,
            kernel_name="python3",
            cwd=str(ROOT),
            progress_bar=False,
        )
    finally:
        if saved is None:
            os.environ.pop("MPLBACKEND")
        else:
            os.environ["MPLBACKEND"] = saved
    return name, tmp, params, src


@pytest.mark.notebook
def test_notebook_writes_headline_and_figures(executed):
    name, tmp, params, _ = executed
    headline = json.loads((tmp / "figures" / "headline.json").read_text())
    config = CONFIGS[NOTEBOOKS[name]]
    assert headline["profile"] == "smoke" and headline["seeds"] == 2
    assert set(headline["final_score"]) == {v.name for v in config.variants}
    for v in headline["final_score"].values():
        assert len(v["per_seed"]) == 2 and np.all(np.isfinite(v["per_seed"]))
    # every claim the store can test has its verdict ("untested" ones say why elsewhere)
    assert [c["claim"] for c in headline["claims"]] == [
        c.text for c in config.claims if c.test != "untested"
    ]
    assert all(isinstance(c["holds"], bool) for c in headline["claims"])
    from PIL import Image

    for fig in FIGURES[name]:
        blob = (tmp / "figures" / fig).read_bytes()
        assert blob.startswith(PNG) and len(blob) > 10_000, fig
        # the file says what made it (the page's caption, not drawn over the axes)
        with Image.open(tmp / "figures" / fig) as image:
            assert image.info["Description"].startswith("Profile `smoke`, "), fig
    # the page itself shows the figures (an image output per saved figure at least),
    # with MPLBACKEND=Agg in its environment
    assert page_figures_missing(ROOT / "notebooks" / f"{name}.py", tmp / "out.ipynb") is None
    # the store holds every run, finished
    runs = list((tmp / "results").glob("*/*/*/seed-*/result.json"))
    assert len(runs) == 2 * len(config.variants)


@pytest.mark.notebook
def test_notebook_nbval_lax(executed):
    """nbval-lax on the notebook with the smoke parameters; the runs are in the store."""
    name, tmp, params, src = executed
    prepared = tmp / f"{name}.nbval.ipynb"
    papermill.execute_notebook(
        str(src), str(prepared), parameters=params, prepare_only=True, kernel_name="python3"
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "--nbval-lax",
            "-q",
            "-p",
            "no:cacheprovider",
            "--rootdir",
            str(tmp),
            str(prepared),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
