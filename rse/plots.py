"""Figures: learning curves with intervals over seeds, reward maps, demonstration scatter."""

from __future__ import annotations

from collections.abc import Callable, Sequence

# No backend is forced here: notebooks keep their inline backend (so the book shows the
# figures) and headless scripts get matplotlib's own fallback, Agg.
import matplotlib.pyplot as plt
import numpy as np

from rse.stats import mean_interval


def seed_band(values: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, ...]:
    """Mean over seeds and its Student-t interval at every point
    (:func:`rse.stats.mean_interval`), the interval every decision on a curve's own
    seeds reads (a baseline's level, whether an agent learned). A verdict between two
    curves reads the paired difference's interval instead, which two bands' overlap
    does not show. Near a floor a band can reach values no run had.

    Args:
        values: ``(n_seeds, n_points)``.

    Returns:
        ``(mean, low, high)``, each ``(n_points,)``; ``low == high == mean`` for one seed.
    """
    mean, half = mean_interval(values, confidence)
    return mean, mean - half, mean + half


def plot_curves(
    ax: plt.Axes,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
    styles: dict[str, str] | None = None,
    colors: dict[str, str] | None = None,
    seed_lines: Sequence[str] | None = None,
) -> None:
    """Each labelled curve: its seeds as thin lines, their mean, and the 95% t-band of
    the mean over seeds (:func:`seed_band`).

    Args:
        curves: label → ``(x (n_points,), y (n_seeds, n_points))``.
        styles: label → matplotlib line style (the paper dashes hand-designed rewards).
        colors: label → colour (the same reward in the same colour on every panel).
        seed_lines: the labels whose seeds are drawn (``None``: all).
    """
    for label, (x, y) in curves.items():
        mean, low, high = seed_band(y)
        style = (styles or {}).get(label, "-")
        color = (colors or {}).get(label)
        (line,) = ax.plot(x, mean, style, label=label, color=color)
        color = line.get_color()
        for run in np.atleast_2d(y) if seed_lines is None or label in seed_lines else []:
            ax.plot(x, run, "-", color=color, lw=0.5, alpha=0.35)
        ax.fill_between(x, low, high, color=color, alpha=0.15, lw=0)


def provenance_caption(
    fig: plt.Figure, profile: str, n_seeds: int, run_commits: Sequence[str], drawn_at: str
) -> str:
    """Every figure says which profile, how many seeds and which commit(s) produced its
    runs (from their provenance), and the commit that drew it, as the returned sentence:
    the page's caption under the figure, kept as ``fig.rse_caption`` and written into
    the saved file's metadata (``rse.pages.Page.save``), never drawn over the axes.
    It says in words when code was not committed."""

    def commit_words(c: str) -> str:
        if c.endswith("-dirty"):
            return f"commit {c[:12]} with uncommitted changes"
        return "an unrecorded commit" if c == "unknown" else f"commit {c[:12]}"

    made = (
        "from runs made at " + ", ".join(commit_words(c) for c in run_commits)
        if run_commits
        else "made live from the environment (no stored run)"
    )
    text = (
        f"Profile `{profile}`, {n_seeds} seed{'s' if n_seeds != 1 else ''}, {made}; "
        f"drawn at {commit_words(drawn_at)}."
    )
    fig.rse_caption = text
    return text


def figure_defects(fig) -> list[str]:
    """What a reader would see wrong in a drawn figure: tick labels of one axis that
    overlap each other (``50000100000150000``), and an axis label that runs into another
    panel. One line per defect, naming the panel by its title (or its index)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    defects = []
    axes = [ax for ax in fig.axes if ax.get_visible()]
    for n, ax in enumerate(axes):
        name = ax.get_title() or ax.get_label() or f"panel {n}"
        for which, labels in (("x", ax.get_xticklabels()), ("y", ax.get_yticklabels())):
            boxes = [
                (t.get_text(), t.get_window_extent(renderer))
                for t in labels
                if t.get_visible() and t.get_text().strip()
            ]
            key = (lambda b: b[1].x0) if which == "x" else (lambda b: b[1].y0)
            boxes.sort(key=key)
            for (a, box_a), (b, box_b) in zip(boxes, boxes[1:]):
                if box_a.overlaps(box_b):
                    defects.append(f"{name}: {which} tick labels {a!r} and {b!r} overlap")
        for label in (ax.xaxis.label, ax.yaxis.label):
            if not label.get_text():
                continue
            box = label.get_window_extent(renderer)
            for m, other in enumerate(axes):
                if other is not ax and box.overlaps(other.get_window_extent(renderer)):
                    other_name = other.get_title() or f"panel {m}"
                    defects.append(f"{name}: label {label.get_text()!r} runs into {other_name}")
    return defects


def smallest_font_pt(fig) -> float | None:
    """The smallest font size (points) of any visible, non-empty text of ``fig`` (tick
    labels, legends, titles, annotations); ``None`` for a figure without text."""
    from matplotlib.text import Text

    sizes = [
        float(t.get_fontsize())
        for t in fig.findobj(Text)
        if t.get_visible() and t.get_text().strip() and t.figure is fig
    ]
    return min(sizes) if sizes else None


def reward_map(
    reward_of_states: Callable[[np.ndarray], np.ndarray],
    make_states: Callable[[np.ndarray, np.ndarray], np.ndarray],
    grid: np.ndarray,
    reach: float,
) -> np.ndarray:
    """Average reward per end-effector position (Fig. 3).

    Args:
        reward_of_states: ``(N, state_dim)`` → ``(N,)``.
        make_states: ``(ee positions (G, 2), rng)`` → ``(G, K, state_dim)`` states whose
            end effector is at each position.
        grid: ``(n,)`` coordinates of the square grid.
        reach: positions farther than this from the origin are left NaN.

    Returns:
        ``(n, n)`` map indexed ``[y, x]``.
    """
    xx, yy = np.meshgrid(grid, grid)
    pts = np.stack([xx.ravel(), yy.ravel()], -1)
    inside = np.linalg.norm(pts, axis=1) <= reach
    out = np.full(len(pts), np.nan)
    states = make_states(pts[inside], np.random.default_rng(0))
    g, k, d = states.shape
    out[inside] = reward_of_states(states.reshape(g * k, d)).reshape(g, k).mean(1)
    return out.reshape(len(grid), len(grid))


def show_reward_maps(
    maps: dict[str, np.ndarray], grid: np.ndarray, target: Sequence[float], shared: Sequence[str]
) -> plt.Figure:
    """Panels of Fig. 3; the maps named in ``shared`` share one colour scale, logarithmic
    in the distance from their lowest value (a bounded reward such as ``−tanh`` is near
    its floor over most of the plane, and a linear scale shows that floor alone; here
    values just above it are told apart, and the colour bar keeps the reward's units)."""
    from matplotlib.colors import FuncNorm

    # two a row: the page shows a figure about 780 px wide, which two 3.3-inch panels
    # at 120 dpi fill without being scaled down
    cols = min(2, len(maps))
    rows = -(-len(maps) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.3 * cols, 3.3 * rows), squeeze=False, layout="constrained"
    )
    for ax in axes.flat[len(maps) :]:
        ax.axis("off")
    ext = (grid[0], grid[-1], grid[0], grid[-1])
    norm = None
    if shared:
        lo = min(np.nanmin(maps[k]) for k in shared)
        hi = max(np.nanmax(maps[k]) for k in shared)
        eps = 1e-3 * max(hi - lo, 1e-12)
        norm = FuncNorm(
            (lambda x: np.log10(x - lo + eps), lambda y: 10.0**y + lo - eps), vmin=lo, vmax=hi
        )
    for i, (ax, (title, m)) in enumerate(zip(axes.flat, maps.items())):
        kw = {"norm": norm} if title in shared else {}
        im = ax.imshow(m, origin="lower", extent=ext, cmap="Blues", **kw)
        ax.plot(*target, "o", color="red", ms=5)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([-0.2, 0, 0.2])
        ax.set_yticks([-0.2, 0, 0.2])
        if i % cols == 0:
            ax.set_ylabel("end effector y (m)")
        if i >= len(maps) - cols:
            ax.set_xlabel("end effector x (m)")
        bar = fig.colorbar(im, ax=ax, shrink=0.8)
        bar.set_label("reward", fontsize=8)
        bar.ax.tick_params(labelsize=8)
        if title in shared:
            bar.set_ticks(lo + (hi - lo) * np.array([0.0, 0.01, 0.1, 1.0]))
    return fig
