"""The book's tooling, what ``make pages`` and the tests call around the notebooks:
the scoreboard and the tables of experiments and costs that the intro and the
rerun page include, the check for numbers typed by hand, the rerun commands of
a page, and the executed notebooks' checks (figures shown, parameters hidden)."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path

from rse import pipeline
from rse.configs import CONFIGS, make_config, seeds_text
from rse.configs.base import kind_name
from rse.report.claims import UNTESTED, VERDICTS
from rse.report.plan import (
    claims_as_planned,
    load_plan,
    plan_for,
    plan_outcomes,
    planned_runs,
    spent_core_h,
)
from rse.report.tables import SCOREBOARD_HEADER, scoreboard_rows, typeset, verdict_badge
from rse.store import REPO_ROOT
from rse.store_layout import PROVENANCE_FILE


def _experiments(results: Path, profile: str):
    """Every registered experiment's config and store at ``profile``, the paper's order."""
    for name in sorted(CONFIGS, key=lambda n: CONFIGS[n].section):
        config = make_config(name, profile)
        yield config, pipeline.store_for(config, profile, results)


def scoreboard(results: Path, profile: str = "default") -> str:
    """The book's scoreboard: :func:`scoreboard_rows` of every registered experiment
    at its book seeds, in the paper's order."""
    rows = [SCOREBOARD_HEADER]
    for config, store in _experiments(results, profile):
        seeds = range(config.book_seeds)
        rows.append(scoreboard_rows(config, store, seeds, plan_for(config, store, seeds)))
    return "\n".join(rows) + "\n"


def scoreboard_tally(results: Path, profile: str = "default") -> str:
    """The scoreboard's verdicts counted (:func:`tally`), what the book says first."""
    verdicts: list[str] = []
    for config, store in _experiments(results, profile):
        tested = {
            c.claim: c.verdict
            for c in claims_as_planned(
                config,
                store,
                range(config.book_seeds),
                plan_for(config, store, range(config.book_seeds)),
            )
        }
        verdicts += [
            UNTESTED if claim.test == "untested" else tested.get(claim.text, "pending")
            for claim in config.claims
        ]
    return tally(verdicts) + "\n"


def later_methods(results: Path, profile: str = "default") -> str:
    """The paper's best estimated rewards against the state-only methods after it
    (GAIfO, BCO), with BC and the baseline, for every experiment that has them
    (:func:`rse.report.later_methods.later_table`), at the book's seeds."""
    from rse.report import later_methods

    rows = [later_methods.HEADER]
    for config, store in _experiments(results, profile):
        if later_methods.compared_methods(config):
            table = later_methods.later_table(config, store, range(config.book_seeds), header=False)
            rows.append(table.rstrip("\n"))
    return "\n".join(rows) + "\n"


#: the columns of :func:`seed_plans`
SEED_PLANS_HEADER = (
    "| claim (pilot: inconclusive) | pilot: A − B (95% interval) | seeds that would decide it "
    "| planned seeds (expected ±) | at the planned seeds: A − B (95% interval) | verdict "
    "| core-h spent |\n|---|---|---|---|---|---|---|"
)


def _interval(d: float, half: float) -> str:
    return f"{d:+.2f} ({d - half:+.2f}, {d + half:+.2f})"


def seed_plans(results: Path, profile: str = "default") -> str:
    """Markdown: every committed seed plan (``data/plans``) and what it decided: per
    experiment its commit, budget and the core-hours planned and spent; per claim the
    pilot's difference, the seeds that would decide it, the planned count (or why it was
    not extended) and, once the planned runs are in, the difference and verdict there
    (:func:`rse.report.plan.plan_outcomes`). An experiment without a plan that applies
    to its store at ``profile`` is left out."""
    rows = [SEED_PLANS_HEADER]
    for config, store in _experiments(results, profile):
        plan = load_plan(config.experiment)
        if plan is None or plan_for(config, store, plan["pilot_seeds"]) is None:
            continue
        spent = spent_core_h(store, planned_runs(plan))
        rows.append(
            f"| **§{config.section} {config.title}**: plan of `{plan['planned_at_commit'][:7]}` "
            f"on {len(plan['pilot_seeds'])} pilot seeds, budget {plan['budget_core_h']:g} "
            f"core-h; {plan['cost_core_h']:.2f} core-h planned, {spent:.2f} spent | | | | | | |"
        )
        if not plan["claims"]:
            rows.append("| (no claim of the pilot was inconclusive) | | | | | | |")
        for r in plan_outcomes(config, store, plan):
            p = r["pilot"]
            decide = (
                f"{r['seeds_to_decide']} (as {r['would_be']})"
                if r["seeds_to_decide"] is not None
                else "— (at the boundary)"
            )
            c = r["now"]
            if c is None:  # the claim compares other variants since this plan
                planned, final = "re-pointed since the plan: not extended", "—"
                verdict = "see the scoreboard"
            elif r["planned_seeds"] is None:
                planned, final = f"not extended: {r['why_not']}", "—"
                verdict = verdict_badge(c.verdict) + " (the pilot's)"
            else:
                planned = f"{r['planned_seeds']} (±{r['expected_half_width']:.2f})"
                if c.planned is not None:
                    final, verdict = _interval(c.difference, c.interval), verdict_badge(c.verdict)
                else:
                    final, verdict = c.planned_pending, "pending"
            pilot = _interval(p["difference"], p["high"] - p["difference"])
            rows.append(
                f"| {typeset(r['claim'])} | {pilot} "
                f"| {decide} | {planned} | {final} | {verdict} | {r['spent_core_h']:.2f} |"
            )
    return "\n".join(rows) + "\n"


def tally(verdicts: list[str]) -> str:
    """One line: how many claims got each verdict (``"pending"``: not all runs in),
    each level with its badge, the levels in the rule's order."""
    counts = {v: verdicts.count(v) for v in (*VERDICTS, UNTESTED, "pending") if v in verdicts}
    parts = [
        f'<span class="tally-item">{verdict_badge(v) if v != "pending" else v} <b>{n}</b></span>'
        for v, n in counts.items()
    ]  # a badge and its count never part at a line's end
    return f"**{len(verdicts)} claims:** " + " · ".join(parts)


#: a count of what a profile sets (its budgets and training sizes), as prose states it
_BUDGET_NUMBER = (
    r"(?<![×\d,.])\b\d[\d,.]*\s*[kM]?\s+(?:agent\s+|training\s+|evaluation\s+)?"
    r"(?:epochs?|episodes?|steps|frames|seeds|transitions|games|core-hours)\b"
    r"|\bbatch(?:\s+size)?\s+(?:of\s+)?\d+"
)


#: words that say a clause reports the paper's (or a cited work's) number, not ours
_CITED = re.compile(r"paper|§|Lau|Pathak|footnote|eq\.|Fig\.|Lillicrap|Mnih|human", re.I)


def untied_numbers(markdown: str) -> list[str]:
    """The clauses of ``markdown`` (a page's prose) that state a budget or training size
    (``50 episodes``, ``batch 256``, ``3 seeds``) typed by hand: not in code (backticks),
    not a glued value, and not attributed to the paper or a cited work in the same
    clause. A page states its own such numbers from the config (the config and scale
    tables, ``page.findings()``), so prose and tables cannot disagree."""
    text = re.sub(r"`[^`]*`", "", markdown)
    text = re.sub(r"\{glue:[a-z]*\}", "", text)
    out = []
    for clause in re.split(r"[.;]\s|[()]", text.replace("\n", " ")):
        if re.search(_BUDGET_NUMBER, clause) and not _CITED.search(clause):
            out.append(clause.strip())
    return out


def page_notebooks(notebooks: Path) -> dict[Path, str]:
    """Every page ``notebooks/NN_*.py`` and the experiment it opens (its one
    ``Page.open("…")``); a page that opens none or several is an error."""

    out = {}
    for path in sorted(notebooks.glob("[0-9][0-9]_*.py")):
        opened = re.findall(r'Page\.open\(\s*"([a-z_0-9]+)"', path.read_text())
        if len(opened) != 1:
            raise ValueError(f"{path}: opens {opened}; a page opens one experiment")
        out[path] = opened[0]
    return out


def rerun_commands(
    experiment: str,
    profile: str = "paper",
    seeds: int | Sequence[int] | None = None,
    jobs: int = 2,
    notebooks: Path | None = None,
) -> str:
    """The shell commands, from the repository root, that train ``experiment``'s runs
    at ``profile`` (and ``seeds``: a count, a list, or ``None`` for the book's) and draw
    its page from them with papermill, into ``/tmp``: a page shows them as written.
    ``notebooks``: the pages' folder (default: the repository's ``notebooks/``, found
    from this package's location, whatever the working directory)."""
    notebooks = notebooks or Path(__file__).resolve().parent.parent / "notebooks"
    page = next(p for p, e in page_notebooks(notebooks).items() if e == experiment)
    if seeds is None:
        seed_arg, seed_param = "", ""
    else:
        text = str(seeds) if isinstance(seeds, int) else seeds_text(seeds)
        seed_arg, seed_param = f" --seeds {text}", f' -p seeds "{text}"'
    out = f"/tmp/{page.stem}-{profile}"
    return (
        "export SDL_VIDEODRIVER=dummy PYTHONHASHSEED=0   # headless; hashing as `make book`\n"
        f"python -m rse run {experiment} --profile {profile}{seed_arg} --jobs {jobs}\n"
        f"papermill -k python3 --cwd . notebooks/{page.stem}.ipynb {out}.ipynb \\\n"
        f"    -p profile {profile}{seed_param} -p figures_dir {out}-figures\n"
    )


#: the agent each settings type trains, as the book names it
AGENT_NAMES = {"DDPGSettings": "DDPG", "DQNSettings": "DQN", "A2CSettings": "A2C (the paper: A3C)"}


def experiments_table(notebooks: Path) -> str:
    """Markdown: one row per registered experiment (``rse.configs.CONFIGS``): its
    section, title, state models, agent and page (the notebook in ``notebooks`` that
    opens it), for the book's introduction."""

    pages = {experiment: path.stem for path, experiment in page_notebooks(notebooks).items()}
    rows = ["| § | experiment | state models | agent | page |", "|---|---|---|---|---|"]
    for name, cls in sorted(CONFIGS.items(), key=lambda kv: kv[1].section):
        kinds = ", ".join(dict.fromkeys(kind_name(m.kind) for m in cls.state_models))
        agent = AGENT_NAMES[type(make_config(name, "smoke").agent_settings).__name__]
        page = f"{{doc}}`_executed/{pages[name]}`" if name in pages else "(no page)"
        rows.append(f"| {cls.section} | {cls.title} | {kinds} | {agent} | {page} |")
    return "\n".join(rows) + "\n"


#: how a page's source saves a figure: ``page.save(fig, "….png")`` or
#: ``page.ablation_figure(names, "….png", …)`` (names: a list or a variable)
_SAVED_FIGURE = re.compile(
    r'page\.(?:save\(\s*\w+|ablation_figure\(\s*(?:\[[^\]]*\]|\w+))\s*,\s*"([^"]+\.png)"'
)


def saved_figures(source: str) -> list[str]:
    """The files a page's source (its text) saves its figures as: those of
    :data:`_SAVED_FIGURE`, and ``losses.png`` where it calls ``page.loss_figure()``."""
    names = _SAVED_FIGURE.findall(source)
    return names + (["losses.png"] if "page.loss_figure()" in source else [])


def page_figures_missing(source: Path, executed: Path) -> str | None:
    """Whether an executed page shows at least one image per figure its source saves
    (:func:`saved_figures`): ``None`` if it does, else the reason. ``make book`` fails
    on a page that does not (a matplotlib backend without inline output, e.g.
    ``MPLBACKEND=Agg`` in the environment, used to build pages with no figure)."""

    saved = len(saved_figures(source.read_text()))
    cells = json.loads(executed.read_text())["cells"]
    shown = sum("image/png" in o.get("data", {}) for c in cells for o in c.get("outputs", []))
    if shown < saved:
        return f"{executed}: shows {shown} figures, its source {source.name} saves {saved}"
    return None


def remove_injected_parameters(executed: Path) -> None:
    """Remove from an executed page the source of the parameters cell papermill injects
    (tag ``remove-input``), as of the page's own set-up cells: the page opens with its
    scoreboard rows, whose line below says the profile, seeds, store and commit."""

    nb = json.loads(executed.read_text())
    for cell in nb["cells"]:
        tags = cell.get("metadata", {}).get("tags", [])
        if "injected-parameters" in tags and "remove-input" not in tags:
            cell["metadata"]["tags"] = [*tags, "remove-input"]
    executed.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")


def measured_rate(store, variant: str = "*") -> tuple[float, int] | None:
    """Agent steps per core-second of a store's finished agent runs (of one reward, or
    of all: ``"*"``), from their provenance (a batch's wall time is shared by its runs),
    and how many runs it rests on; ``None`` without any. Behaviour cloning has no agent
    steps and is left out."""

    steps = seconds = 0.0
    runs = 0
    for result_file in store.dir.glob(f"{variant}/seed-*/result.json"):
        result = json.loads(result_file.read_text())
        if not result.get("timesteps") or result["timesteps"][-1] == 0:
            continue
        if "behaviour cloning" in str(result.get("learner", "")):
            continue
        prov = json.loads((result_file.parent / PROVENANCE_FILE).read_text())
        steps += result["timesteps"][-1]
        seconds += prov["wall_time_s"] / result.get("batch", 1)
        runs += 1
    return (steps / seconds, runs) if runs else None


#: the idle rates of ``python benchmarks/throughput.py --only pipeline``
IDLE_RATES = REPO_ROOT / "benchmarks" / "results-pipeline.json"


def idle_rates(path: Path = IDLE_RATES) -> dict[str, float]:
    """Agent steps per second of one idle core, per experiment, as the pipeline
    benchmark measured them (a DDPG experiment's batch of one agent per variant; Flappy
    Bird's and Mario's estimated reward, their slowest run); ``{}`` without the file."""
    if not path.exists():
        return {}
    known = json.loads(path.read_text())
    return {name: float(entry["agent_steps_per_s"]) for name, entry in known.items()}


def agent_core_hours(
    name: str, profile: str, results: Path, rates: dict[str, float] | None = None
) -> tuple[str, float | None]:
    """The core-hours of an experiment's agents at ``profile`` (every RL curve at the
    book's seeds; experts and state models not counted), and the rate they rest on as
    the cost table writes it: the pipeline benchmark's idle rate (:func:`idle_rates`,
    or ``rates``), else the committed ``default`` runs' (:func:`measured_rate`: each
    reward's where its runs are measured, else the store's over all rewards), else
    ``("not measured", None)``."""
    idle = idle_rates() if rates is None else rates
    config = make_config(name, profile)
    rl = [v for v in config.variants if not v.behaviour_cloning]
    if name in idle:
        steps = config.book_seeds * sum(config.agent_steps_of(v.name) for v in rl)
        return f"{idle[name]:.0f} (idle)", steps / idle[name] / 3600
    default_store = pipeline.store_for(make_config(name, "default"), "default", results)
    measured = measured_rate(default_store)
    if measured is None:
        return "not measured", None
    core_seconds = 0.0
    for v in rl:
        own = measured_rate(default_store, v.name) or measured
        core_seconds += config.book_seeds * config.agent_steps_of(v.name) / own[0]
    return f"{measured[0]:.0f} ({measured[1]})", core_seconds / 3600


def preparation_core_hours(results: Path, profile: str = "default") -> float:
    """The core-hours the stores of ``profile`` under ``results`` spent before any agent:
    their experts, demonstrations and state models (each step's recorded wall time, on
    one core)."""
    from rse import pipeline
    from rse.store_layout import DEMOS, EXPERT, model_key

    total = 0.0
    for name in CONFIGS:
        config = make_config(name, profile)
        store = pipeline.store_for(config, profile, results)
        steps = [EXPERT, DEMOS, *(model_key(m.name) for m in config.state_models)]
        for step in steps:
            if store.is_done(step):
                total += float(store.provenance(step).get("wall_time_s") or 0.0)
    return total / 3600


#: each profile in a few words, where the book first names it (the rerun page's
#: "Profiles" section, label ``profiles``, says it in full)
PROFILE_MEANS = {
    "smoke": "a few steps of everything, which checks the plumbing",
    "default": (
        "the profile the book shows: the paper's settings with smaller agent budgets and "
        "training sizes"
    ),
    "paper": "the paper's settings, our guess where the paper gives none",
}


def book_cost_sentence(results: Path, profile: str = "default") -> str:
    """One sentence: the core-hours of every page's agents at ``profile``
    (:func:`agent_core_hours`), summed over the experiments whose rate is measured, and
    what the stores' experts, demonstrations and state models took before them
    (:func:`preparation_core_hours`)."""
    hours = [agent_core_hours(name, profile, results)[1] for name in CONFIGS]
    known = [h for h in hours if h is not None]
    if not known:
        return ""
    missing = len(hours) - len(known)
    rest = f" ({missing} experiment(s) not measured)" if missing else ""
    before = preparation_core_hours(results, profile)
    means = (
        f" ({PROFILE_MEANS[profile]}; {{ref}}`the profiles <profiles>`)"
        if profile in PROFILE_MEANS
        else ""
    )
    return (
        f"Training every agent of the book at `{profile}`{means} takes about "
        f"{sum(known):,.0f} core-hours{rest}, at the idle rates of the "
        "{ref}`cost table <cost-table>`; "
        "each page gives its own beside its commands. Before the agents, the experts, "
        f"demonstrations and state models of its stores took {before:,.0f} core-hours more "
        "(their recorded wall times, partly measured under load).\n"
    )


def profile_costs(
    results: Path,
    profiles: Sequence[str] = ("smoke", "default", "paper"),
    rates: dict[str, float] | None = None,
) -> str:
    """Markdown: per experiment and profile, the agent steps of its figure (every RL
    curve at the book's seeds), the core-hours they take (:func:`agent_core_hours`, at
    ``rates`` or the benchmark's idle rates), the hours on 32 cores (the
    core-hours over the cores the runs can use: one run per core, at most one per run),
    one task's memory
    (:func:`rse.pipeline.task_memory_bytes`, the largest batch of the local pool
    of two processes), and the disk its results store takes where one is in
    ``results`` (measured; "no store" otherwise). The expert's and the models' training
    is not counted in the hours."""

    rows = [
        "| experiment | profile | RL runs | agent steps "
        "| at (steps/s per core: idle, or runs measured) | core-hours | hours on 32 cores "
        "| memory of a task | disk of its store |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in sorted(CONFIGS, key=lambda n: CONFIGS[n].section):
        for profile in profiles:
            config = make_config(name, profile)
            rl = [v for v in config.variants if not v.behaviour_cloning]
            steps = config.book_seeds * sum(config.agent_steps_of(v.name) for v in rl)
            runs = [(v, s) for s in range(config.book_seeds) for v in rl]
            planned = pipeline.plan_tasks(config, runs, 2, lambda _: None)
            batch = max((len(t) for t, _ in planned), default=1)
            try:
                memory = f"{pipeline.task_memory_bytes(config, runs[:batch]) / 2**30:.1f} GiB"
            except Exception as e:  # an env this machine cannot make (Mario without its ROM)
                memory = f"unknown ({type(e).__name__})"
            rate, core_hours = agent_core_hours(name, profile, results, rates)
            hours, wall = "—", "—"
            if core_hours is not None:
                hours = f"{core_hours:.1f}"
                wall = f"{core_hours / min(32, len(runs)):.1f}"  # one run or batch per core
            store = pipeline.store_for(config, profile, results).dir
            disk = (
                f"{sum(f.stat().st_size for f in store.rglob('*') if f.is_file()) / 2**20:.1f} MiB"
                if store.is_dir()
                else "no store"
            )
            rows.append(
                f"| {name} | {profile} | {len(runs)} | {steps:,} | {rate} | {hours} | {wall} "
                f"| {memory} | {disk} |"
            )
    return "\n".join(rows) + "\n"


#: what a built page must never show: the folders of the machine that built it
MACHINE_PATHS = (str(REPO_ROOT), str(Path.home()) + "/")
#: an absolute path under a root where machines keep checkouts and homes (another
#: machine's, which :data:`MACHINE_PATHS` cannot name); ``/tmp`` is left out: the
#: rerun commands write there on purpose
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:home|Users|root|work|check|mnt|srv|scratch)/\S+")


def html_defects(html_dir: Path) -> list[str]:
    """What a reader would see wrong in the built book (``book/_build/html``): a
    machine's path (:data:`MACHINE_PATHS`) or a markdown table row left as text (a
    ``| … |`` line outside any table), one line per defect naming its page."""
    import html as html_text

    defects = []
    for page in sorted(Path(html_dir).rglob("*.html")):
        raw = page.read_text(errors="replace")
        raw = re.sub(r"<(script|style)\b.*?</\1>", " ", raw, flags=re.S)
        text = html_text.unescape(re.sub(r"<[^>]+>", " ", raw))
        name = page.relative_to(html_dir)
        shown = [path for path in MACHINE_PATHS if path in text]
        shown += [m for m in MACHINE_PATH.findall(text) if not any(p in m for p in shown)]
        for path in shown:
            defects.append(f"{name}: shows the machine's path {path}")
        rows = re.findall(r"^[ \t]*\|[^\n]*\|[ \t]*$", text, flags=re.M)
        if rows:
            defects.append(
                f"{name}: {len(rows)} markdown table row(s) left as text: {rows[0].strip()[:60]}"
            )
    return defects
