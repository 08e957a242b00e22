"""What every experiment page (notebook) does around its own figures: open the store,
train what is missing, draw the score figure, and report tables and headline numbers."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rse import book, pipeline, report
from rse.configs import ExperimentConfig, make_config, seed_list
from rse.demos import Demos
from rse.pipeline.context import REPO_ROOT
from rse.reward_check_rule import RewardCheck
from rse.store import ResultsStore, git_commit, shown_path
from rse.store_layout import REWARD_CHECK, model_key, run_key

#: the resolution of every saved figure (what the page shows is the saved file)
FIGURE_DPI = 100
#: the line of ``benchmarks/lstm_readings-*.md`` that ends its summary
LSTM_READINGS_EVERY_EPOCH = "Every epoch measured"


@dataclass
class Page:
    """One experiment at one profile, as a notebook shows it.

    Attributes:
        config: the frozen config. store: its results store. figures: where figures and
        ``headline.json`` go. seeds: the agent seeds. commit: the commit drawing the page.
    """

    profile: str
    config: ExperimentConfig
    store: ResultsStore
    figures: Path
    seeds: list[int]
    commit: str
    _losses: dict[str, tuple[float, float, float | None]] | None = field(
        default=None, init=False, repr=False
    )

    @classmethod
    def open(
        cls,
        experiment: str,
        profile: str,
        seeds: int | Sequence[int] | None,
        results_dir: str | os.PathLike | None,
        figures_dir: str | os.PathLike,
    ) -> Page:
        """``seeds``: a count (seeds 0 … n−1), the seeds themselves (``[3, 4, 5]``), or
        ``None``: the seeds the book shows (``config.book_seeds``)."""
        config = make_config(experiment, profile)
        store = pipeline.store_for(config, profile, results_dir or pipeline.DEFAULT_RESULTS)
        figures = Path(figures_dir)
        figures.mkdir(parents=True, exist_ok=True)
        chosen = seed_list(config.book_seeds if seeds is None else seeds)
        return cls(profile, config, store, figures, chosen, git_commit())

    @property
    def provenance(self) -> str:
        """The profile, seeds, store (relative to the repository) and commit this page
        is drawn from, as one line."""
        return (
            f"profile `{self.profile}`, seeds {self.seeds}, store "
            f"`{shown_path(self.store.dir)}`, commit `{self.commit[:12]}`"
        )

    @property
    def labels(self) -> dict[str, str]:
        return {v.name: v.label for v in self.config.variants}

    @property
    def model_labels(self) -> dict[str, str]:
        """Each state model by the rewards it gives
        (:meth:`~rse.configs.ExperimentConfig.model_label`), as the tables name it."""
        return {m.name: self.config.model_label(m.name) for m in self.config.state_models}

    def caption(self, fig, names: list[str], n_seeds: int = 1) -> None:
        """Profile, seeds and the commits of the runs ``names`` under the figure."""
        from rse.plots import provenance_caption

        provenance_caption(fig, self.profile, n_seeds, self.store.commits(names), self.commit)

    def save(self, fig, name: str) -> None:
        """Write the figure to ``figures/name`` (its caption in the file's
        ``Description`` metadata), show it on the page with its caption as text
        (profile, seeds, commits: :meth:`caption`, or the drawing commit alone), and close
        it (so a later ``plt.show()`` does not show it twice). A figure with overlapping
        tick labels or an axis label in another panel (:func:`rse.plots.figure_defects`)
        is not saved: the page fails, naming them."""
        import matplotlib.pyplot as plt
        from IPython.display import Image, Markdown, display

        from rse.plots import figure_defects, smallest_font_pt

        if defects := figure_defects(fig):
            plt.close(fig)
            raise ValueError(f"figure {name}: " + "; ".join(defects))
        if getattr(fig, "rse_caption", None) is None:
            self.caption(fig, [])
        # the smallest font and the dpi travel in the file: the book check reads them
        metadata = {"Description": fig.rse_caption, "dpi": str(FIGURE_DPI)}
        if (smallest := smallest_font_pt(fig)) is not None:
            metadata["min_font_pt"] = f"{smallest:g}"
        path = self.figures / name
        fig.savefig(path, dpi=FIGURE_DPI, bbox_inches="tight", metadata=metadata)
        display(Image(filename=str(path)))  # the page shows the file it names
        display(Markdown(f"*{fig.rse_caption}*"))
        plt.close(fig)

    def describe_expert(self, expert_result: dict[str, Any]) -> None:
        """Print the expert's and a random policy's measure (score 1 and 0) and, for a
        trained expert, its training evaluations' best and last: the final actor is the
        expert (the paper's: an agent trained so many episodes), not the best one."""
        m = self.config.measure
        expert, random = expert_result[f"expert_{m}"], expert_result[f"random_{m}"]
        print(f"expert: mean {m} {expert:.4f}, random policy: {random:.4f}")
        curve = expert_result.get("curve")
        if curve:
            values = np.asarray(curve[m], dtype=float)
            best = int(values.argmin()) if expert < random else int(values.argmax())
            print(
                f"its training evaluations: best {values[best]:.4f} at episode "
                f"{curve['episode'][best]:,}, last {values[-1]:.4f} at episode "
                f"{curve['episode'][-1]:,} (the last actor is the expert)"
            )

    def describe_demos(self, demos: Demos) -> None:
        """Print the demonstrations and, where the committed file is a re-recording,
        what :func:`rse.pipeline.demos_note` says of it."""
        print(demos)
        if note := pipeline.demos_note(self.store):
            print(note)

    @property
    def trains(self) -> bool:
        """Whether the page fits and trains what the store lacks: not with ``RSE_TRAIN=0``
        in the environment (``make pages``), which draws the store as it is."""
        return os.environ.get("RSE_TRAIN", "1") != "0"

    def state_models(self, demos: Demos) -> dict[str, Any]:
        """name → each of ``config.state_models``, fitted where the store lacks it; when
        the page does not train (:attr:`trains`), the stored ones only, and a line names
        the others."""
        specs = [
            s
            for s in self.config.state_models
            if self.trains or self.store.is_done(model_key(s.name))
        ]
        missing = [s.name for s in self.config.state_models if s not in specs]
        if missing:
            print(f"not in the store yet (this page fits nothing): {', '.join(missing)}")
        return {
            s.name: pipeline.ensure_state_model(self.config, self.store, s, demos) for s in specs
        }

    def reward_check(self, expert) -> dict[str, Any] | None:
        """The stored reward check (``rse.pipeline.ensure_reward_check``), extended to the
        rewards it lacks; when the page does not train (:attr:`trains`), as stored (rows
        of rewards whose models are not in yet left out; ``None`` before any)."""
        if self.trains:
            return pipeline.ensure_reward_check(self.config, self.store, expert)
        return self.store.result(REWARD_CHECK) if self.store.is_done(REWARD_CHECK) else None

    def train(self, jobs: int = 1) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Train the runs the store lacks; return the normalized-score curves of the
        rewards whose runs are all done. When the page does not train (:attr:`trains`)
        the page is drawn from the store as it is, a reward with missing runs left out
        and its claims pending."""
        if self.trains:
            here = str(self.store.dir)  # a page shows the store relative to the repository
            pipeline.run_experiment(
                self.config,
                self.profile,
                self.seeds,
                self.store.root,
                jobs=jobs,
                progress=False,
                log=lambda line: print(line.replace(here, shown_path(here))),
            )
        return self.curves()

    def curves(self, key: str = "score") -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return report.load_curves(self.config, self.store, self.seeds, key)

    def ablation_figure(
        self, names: Sequence[str], filename: str, key: str = "score", ylabel: str = ""
    ) -> None:
        """Draw the ``key`` curves of the variants ``names`` whose runs are all in on one
        axis (seeds thin, mean and 95% t-band), with the caption of the runs drawn; save
        it as ``filename`` and show it. ``ylabel``: the axis' (default: the key's, "normalized
        score" for the score)."""
        import matplotlib.pyplot as plt

        from rse.plots import plot_curves
        from rse.report.figures import variant_colours

        curves = self.curves(key)
        shown = [k for k in names if k in curves]
        fig, ax = plt.subplots(figsize=(6.5, 3.5 + 0.2 * -(-len(shown) // 2)), layout="constrained")
        colours = variant_colours(self.config)  # each reward as on the page's other figures
        plot_curves(
            ax,
            {self.labels[k]: curves[k] for k in shown},
            colors={self.labels[k]: colours[k] for k in shown},
        )
        xlabel = "training episode" if self.config.curve_x == "episode" else "training step"
        if not ylabel:  # the key's, as the score figure names it
            ylabel = (
                "normalized score"
                if key == "score"
                else self.config.measure_label
                if key == self.config.measure
                else key.replace("_", " ")
            )
        ax.set(xlabel=xlabel, ylabel=ylabel)
        if shown:  # below the axes: the curves stay uncovered
            fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
        self.caption(fig, [run_key(k, s) for k in shown for s in self.seeds], len(self.seeds))
        self.save(fig, filename)

    def score_figure(self, title: str, key: str = "score"):
        """The score figure of normalized scores, or (``key=config.measure``) of the
        task's raw measure."""
        ylabel = "normalized score" if key == "score" else self.config.measure_label
        return report.score_figure(
            self.config,
            self.store,
            self.curves(key),
            self.profile,
            self.seeds,
            self.commit,
            title,
            ylabel=ylabel,
            key=key,
        )

    def forest_figure(self, key: str = "score"):
        """Final scores per reward with intervals and what the paper says of each
        (:func:`rse.report.forest_figure`), of normalized scores or the measure ``key``."""
        xlabel = "final normalized score" if key == "score" else self.config.measure_label
        return report.forest_figure(
            self.config,
            self.store,
            self.curves(key),
            self.profile,
            self.seeds,
            self.commit,
            key=key,
            xlabel=xlabel,
        )

    def config_table(self) -> str:
        """Markdown, collapsed (one click opens it): every config field, its value and
        its source."""
        table = report.config_table(self.config)
        return (
            f"<details><summary>The config of this profile: {table.count(chr(10)) - 1} "
            f"fields, each with its source (click to open)</summary>\n\n{table}\n\n"
            "</details>\n"
        )

    def scale_table(self, against: str = "paper") -> str:
        """Markdown: the fields where this profile departs from ``against``
        (:func:`rse.report.profile_difference_table`)."""
        return report.profile_difference_table(self.config, self.profile, against)

    def rerun(self, profile: str = "paper") -> str:
        """Markdown: the commands that train and draw this page at ``profile`` with this
        page's seeds (:func:`rse.book.rerun_commands`)."""
        seeds = None if self.seeds == list(range(self.config.book_seeds)) else self.seeds
        commands = book.rerun_commands(self.config.experiment, profile, seeds)
        return f"```\n{commands}```\n"

    def opening(self, profile: str = "paper") -> str:
        """Markdown: what every page shows first, its rows of the scoreboard
        (:meth:`scoreboard`) with the runs they read (:attr:`provenance`), and the exact
        commands that make it at ``profile`` (:meth:`rerun`)."""
        return (
            f"{self.scoreboard()}\n\n"
            "**This experiment's rows of the scoreboard** (the introduction has all of "
            f"them), from this page's runs: {self.provenance}. The rest of the page shows "
            "how they were obtained; {ref}`the verdict rule <verdict-rule>` is on the rerun "
            "page.\n\n"
            f"**The exact commands** that make this page at another profile (here "
            f"`{profile}`; the others take the same form), from the repository root: the "
            "first trains what the results store lacks and is resumable; the second reads "
            "the store and draws this page into `/tmp`. `make book` does the same for every "
            f"page at `default`.{self.cost_sentence(profile)}\n\n{self.rerun(profile)}"
        )

    def cost_sentence(self, profile: str = "paper") -> str:
        """What the agents of this page cost at ``default`` and at ``profile``
        (:func:`rse.book.agent_core_hours`), as a sentence; empty where not measured."""
        costs = []
        for p in dict.fromkeys(("default", profile)):
            _, hours = book.agent_core_hours(self.config.experiment, p, self.store.root)
            if hours is not None:
                costs.append(f"about {hours:,.1f} core-hours at `{p}`")
        if not costs:
            return ""
        return (
            f" Training the agents takes {' and '.join(costs)} on one core of the machine "
            "the benchmarks ran on (the {ref}`cost table <cost-table>`; the expert and the "
            "state models, minutes to hours more, are not counted)."
        )

    def loss_figure(self) -> None:
        """Show the training loss per epoch of every state model, with its caption, and
        save it as ``losses.png``."""
        fig, drawn = report.loss_figure(self.config, self.store)
        self.caption(fig, drawn)
        self.save(fig, "losses.png")

    def final_loss_table(self, demos: Demos) -> str:
        """Markdown: what the loss curve does not show, and each state model's last-epoch
        loss beside its loss at the weights it ended with
        (:func:`rse.pipeline.final_losses`)."""
        lead = (
            "The loss curve averages each epoch over weights that change while it runs "
            "(and, for a model with dropout, over dropped units); the reward uses the "
            "weights the fit ended with. Their loss on the same data, in eval mode, "
            "beside the last epoch's: a ratio well above 1 is a fit that ended on a noisy "
            "iterate (Adam at a fixed learning rate, no decay), whose reward pays the "
            "expert less than its loss curve suggests."
        )
        return lead + "\n\n" + report.final_loss_table(self._final_losses(demos), self.model_labels)

    def iterate_comparison(self, variants: Sequence[str], demos: Demos) -> str:
        """Markdown: for an ablation that compares rewards on different fits, how far
        each fit's final weights are from its last epoch's loss, and what that leaves of
        the comparison (:func:`rse.report.iterate_comparison`). ``variants``: the
        curves' names; their state models are compared."""
        models = [self.config.variant(v).model for v in variants]
        return report.iterate_comparison(
            self._final_losses(demos), [m for m in models if m], self.model_labels
        )

    def _final_losses(self, demos: Demos) -> dict[str, tuple[float, float, float | None]]:
        """:func:`rse.pipeline.final_losses`, computed once per page."""
        if self._losses is None:
            self._losses = pipeline.final_losses(self.config, self.store, demos)
        return self._losses

    def reward_check_table(self, check: dict[str, Any] | None) -> str:
        """Markdown of the stored reward check (:meth:`reward_check`)."""
        if check is None:
            return "*The reward check is not in the store yet.*"
        return report.stored_reward_check_table(self.config, RewardCheck.from_json(check))

    def lstm_readings(self) -> str:
        """Markdown: the summary of ``benchmarks/lstm_readings-<experiment>.md`` (each
        reading of the LSTM at its last fitted epoch and the committed rule's pick; the
        benchmark writes it from its measurements, and a test holds it to them)."""
        path = REPO_ROOT / "benchmarks" / f"lstm_readings-{self.config.experiment}.md"
        if not path.is_file():
            return f"*{path.name} is not in this checkout.*"
        return path.read_text().split(LSTM_READINGS_EVERY_EPOCH)[0]

    def scoreboard(self) -> str:
        """Markdown: this experiment's rows of the book's scoreboard."""
        from rse.report.plan import plan_for

        plan = plan_for(self.config, self.store, self.seeds)
        rows = report.scoreboard_rows(self.config, self.store, self.seeds, plan)
        return report.SCOREBOARD_HEADER + "\n" + rows + "\n"

    def findings(self) -> str:
        """Markdown of the budget, the baseline's level and every claim's verdict, all
        from the store (:func:`rse.report.findings`)."""
        from rse.report.plan import claims_as_planned, plan_for

        check = None
        if self.store.is_done(REWARD_CHECK):
            check = RewardCheck.from_json(self.store.result(REWARD_CHECK))
        claims = report.claims_on_store(self.config, self.store, self.seeds, self.curves())
        plan = plan_for(self.config, self.store, self.seeds)
        planned = claims_as_planned(self.config, self.store, self.seeds, plan) if plan else []
        return report.findings(self.config, self.store, self.seeds, claims, check, planned)

    def ablation_claims(self) -> str:
        """Markdown: ``config.ablation_claims`` (the paper's claims on ablation variants of
        a setting it does not give; not scoreboard rows), each by the scoreboard's rule on
        this page's seeds (:func:`rse.report.check_claims`); the runs not yet in, counted."""
        from rse.report.tables import typeset

        claims = self.config.ablation_claims
        failing = report.failing_rewards(self.config, self.store)
        rows = report.check_claims(self.config, self.curves(), claims=claims, failing=failing)
        parts = [report.claims_table(rows)] if rows else []
        tested = {r.claim for r in rows}
        for c in claims:
            if c.text not in tested:
                names = [run_key(v, s) for v in (c.a, c.b) if v for s in self.seeds]
                done = sum(map(self.store.is_done, names))
                parts.append(f"*{typeset(c.text)}: pending, {done} of {len(names)} runs in.*")
        return "\n\n".join(parts)

    def later_methods(self, expert) -> str:
        """Markdown: how GAIfO and BCO run (:func:`rse.report.later_methods.methods_description`),
        the paper's best estimated reward against them, behaviour cloning and the baseline
        (:func:`rse.report.later_methods.later_table`), then what GAIfO's
        reward pays the reward check's policies at the end of training (``expert``: the
        stored expert's policy; :func:`rse.pipeline.discriminator_check`)."""
        from rse.report import later_methods

        check = pipeline.discriminator_check(self.config, self.store, expert, "gaifo", self.seeds)
        return (
            later_methods.methods_description(self.config)
            + "\n"
            + later_methods.later_table(self.config, self.store, self.seeds)
            + "\n"
            + later_methods.discriminator_table(self.config, check)
        )

    def episode_table(self) -> str:
        """Markdown of the training episodes' late measures (curves from training)."""
        return report.episode_table(self.config, self.store, self.seeds)

    def report(self) -> dict[str, Any]:
        """Show the final scores, the claims and the wall times (a batch's shared among its
        runs); write ``headline.json``."""
        from IPython.display import Markdown, display

        curves = self.curves()
        final = report.final_scores(curves, self.config.final_evaluations)
        last = self.config.final_evaluations
        measure = report.final_scores(self.curves(self.config.measure), last)
        headline = report.headline(
            self.config, self.store, self.profile, self.seeds, self.commit, curves
        )
        display(
            Markdown(
                "**Final scores** (mean of the last `final_evaluations` evaluations "
                "of each seed; mean ± 95% Student-t interval over seeds):"
            )
        )
        table = report.score_table(final, measure, self.labels, self.config.measure_label)
        display(Markdown(table))
        display(
            Markdown(
                "**The paper's claims**, tested on the seeds' normalized scores "
                "(`final`: the final scores above; `early`: the mean over the first "
                "third of training) by {ref}`the verdict rule <verdict-rule>` "
                "(`rse.report.verdict`), on the 95% interval of the paired difference "
                f'A − B, with {self.config.near_margin:g} as the margin of "near".'
            )
        )
        claims = [report.ClaimResult.from_json(c) for c in headline["claims"]]
        display(Markdown(report.claims_table(claims)))
        display(
            Markdown(
                "**Core-seconds** of every step (a process's wall time on its core), from "
                "the runs' provenance (runs trained in one batch share its time):"
            )
        )
        display(Markdown(report.wall_time_table(self.config, self.store, self.seeds)))
        (self.figures / "headline.json").write_text(json.dumps(headline, indent=1))
        return headline
