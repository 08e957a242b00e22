"""The package's layout keeps its promises: modules of one job (none over 500 lines but
the batched learner), no import circle between its modules, the base configs declare
every attribute the pipeline and the report read of a config, and importing the package
starts no process."""

from __future__ import annotations

import ast
import dataclasses
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from rse.configs.base import DDPGExperimentConfig, ExperimentConfig

RSE = Path(__file__).resolve().parent.parent / "rse"
MAX_LINES = 500
#: modules allowed longer, with their limit: the batched DDPG learner is one algorithm
#: (K agents' update in one process), kept whole
LONGER = {"rse.batched": 700}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(RSE.rglob("*.py")):
        parts = path.relative_to(RSE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


MODULES = _modules()


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules of ``modules`` a file imports, at module level or inside functions
    (a circle through a function-level import is still a circle)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [
                f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                for a in node.names
            ]
        else:
            continue
        out |= {n for n in names if n in modules}
    return out


def import_circle(modules: dict[str, Path]) -> list[str] | None:
    """A circle of imports among ``modules`` (name → file), or ``None``. A submodule's
    import of its own package (whose ``__init__`` collects the submodules' names) is
    not counted as a step back."""
    graph = {
        name: {m for m in _imports(path, modules) if m != name and not name.startswith(m + ".")}
        for name, path in modules.items()
    }
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_module_does_several_jobs_by_its_size():
    long = {n: len(p.read_text().splitlines()) for n, p in MODULES.items()}
    assert {n: k for n, k in long.items() if k > LONGER.get(n, MAX_LINES)} == {}


def test_no_import_circle():
    circle = import_circle(MODULES)
    assert circle is None, "import circle: " + " → ".join(circle or [])


def test_the_circle_check_finds_a_circle(tmp_path):
    """The check is not vacuous: a function-level import that closes a circle is found."""
    (tmp_path / "a.py").write_text("from rse import b\n")
    (tmp_path / "b.py").write_text("def f():\n    from rse.a import x\n")
    (tmp_path / "c.py").write_text("from rse import a\n")
    fake = {f"rse.{n}": tmp_path / f"{n}.py" for n in "abc"}
    assert import_circle(fake) == ["rse.a", "rse.b", "rse.a"]
    (tmp_path / "b.py").write_text("import numpy\n")
    assert import_circle(fake) is None


#: where the pipeline and the report read a config: every attribute read of ``config``
#: there must be declared by a base config
READERS = ["rse/pipeline", "rse/report", "rse/book.py", "rse/pages.py", "rse/cluster.py"]


def _config_reads() -> dict[str, set[str]]:
    reads: dict[str, set[str]] = {}
    for reader in READERS:
        root = RSE.parent / reader
        for path in [root] if root.is_file() else sorted(root.glob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if (
                    isinstance(node, ast.Attribute)
                    and isinstance(node.value, ast.Name)
                    and node.value.id == "config"
                ):
                    reads.setdefault(node.attr, set()).add(path.name)
    return reads


def _declared(cls: type) -> set[str]:
    return (
        {f.name for f in dataclasses.fields(cls)}
        | {n for c in cls.__mro__ for n in vars(c)}
        | set(getattr(cls, "__annotations__", {}))
    )


def test_the_base_configs_declare_what_the_pipeline_reads():
    """``ExperimentConfig`` (and, for the DDPG-only steps, ``DDPGExperimentConfig``)
    declare every attribute the pipeline, the report and the book read of a config: an
    experiment's own fields stay its own (Mario's ζ calibration is its config's
    ``model_calibration``, not the pipeline's)."""
    declared = _declared(ExperimentConfig) | _declared(DDPGExperimentConfig)
    reads = _config_reads()
    assert len(reads) > 40  # the scan sees the pipeline's reads
    assert {a: sorted(f) for a, f in reads.items() if a not in declared} == {}


#: an imported name → the distribution that provides it, where the two differ
DISTRIBUTIONS = {
    "PIL": "pillow",
    "stable_baselines3": "stable-baselines3",
    "pybullet_data": "pybullet",
    "gym_super_mario_bros": "gym-super-mario-bros",
    "nes_py": "nes-py",
    "IPython": "ipython",
}


def _third_party_imports() -> set[str]:
    out = set()
    for path in MODULES.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out.add(node.module.split(".")[0])
    return {n for n in out if n != "rse" and n not in sys.stdlib_module_names}


#: run in a fresh interpreter: every way of starting a process is recorded, the package
#: and its main entry points imported, then the commit read (which must start one)
_SPY = """
import os, subprocess, sys
calls = []
def spy(name, original):
    def wrapper(*args, **kwargs):
        calls.append((name, args[1] if name == "Popen" else args[:1]))
        return original(*args, **kwargs)
    return wrapper
subprocess.Popen.__init__ = spy("Popen", subprocess.Popen.__init__)
for name in ("system", "fork", "posix_spawn", "posix_spawnp", "execv", "execve"):
    setattr(os, name, spy(name, getattr(os, name)))
import rse, rse.cli, rse.pipeline, rse.report, rse.pages, rse.book, rse.cluster
assert rse.__file__.startswith(sys.argv[1]), rse.__file__
assert not calls, calls
assert "ray" not in sys.modules  # imported by the Ray backend only, when it runs
from rse.store import process_commit
process_commit()
assert calls and process_commit() == rse.store.git_commit(), calls
"""


@pytest.mark.integration
def test_importing_the_package_starts_no_process():
    """``import rse`` (and its CLI, pipeline, report, pages and Ray backend) runs no git
    or any other subprocess, and imports no Ray: the commit a step records is read on
    first use (:func:`rse.provenance.process_commit`), and that read does start one."""
    env = {**os.environ, "PYTHONPATH": str(RSE.parent)}
    done = subprocess.run(
        [sys.executable, "-c", _SPY, str(RSE)], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]


def test_every_import_is_a_declared_dependency():
    """``pyproject.toml`` declares (as a range or an extra) every package that ``rse``
    imports, so that ``pip install .`` outside the locks gets what it needs."""
    project = tomllib.loads((RSE.parent / "pyproject.toml").read_text())["project"]
    specs = project["dependencies"] + [
        d for extra in project["optional-dependencies"].values() for d in extra
    ]
    declared = {spec.split(">")[0].split("=")[0].split("<")[0].strip().lower() for spec in specs}
    imported = {DISTRIBUTIONS.get(n, n).lower() for n in _third_party_imports()}
    assert {"numpy", "torch", "scipy"} <= imported  # the scan sees the imports
    assert sorted(imported - declared) == []
    assert not any("==" in spec for spec in project["dependencies"])  # the locks pin


def test_every_file_the_book_includes_exists():
    """A missing included file (a benchmark's table not yet written) breaks the book."""
    import re

    book = RSE.parent / "book"
    makefile = (RSE.parent / "Makefile").read_text()
    written = set(re.findall(r"Path\('book/(_generated/[^']+)'\)\.write_text", makefile))
    assert written  # the scan sees the Makefile's generated pages
    for page in book.glob("*.md"):
        for target in re.findall(r"```\{include\}\s+(\S+)", page.read_text()):
            if target.startswith("_generated/"):  # written by `make pages`, not committed
                assert target in written, f"{page.name} includes {target}; no make target writes it"
            else:
                assert (book / target).is_file(), f"{page.name} includes {target}, which is missing"


def test_an_included_page_title_is_moved_below_the_including_pages():
    """An included file's own ``#`` title would land at page-title level in the book's
    sidebar unless its include moves it down (``:heading-offset:``)."""
    import re

    book = RSE.parent / "book"
    for page in book.glob("*.md"):
        for target, options in re.findall(
            r"```\{include\}\s+(\S+)\n((?::[^\n]*\n)*)```", page.read_text()
        ):
            path = book / target
            if target.startswith("_generated/") or not path.is_file():
                continue
            titled = any(line.startswith("# ") for line in path.read_text().splitlines())
            if titled:
                assert ":heading-offset:" in options, (
                    f"{page.name}: {target} needs :heading-offset:"
                )
