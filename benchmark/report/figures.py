"""The report's PNG figures (matplotlib, Agg backend; imported only when a figure is drawn).

* :func:`mastery_curves`: % mastered over steps per teacher, mean ± standard error over seeds, one
  panel per expert-knowledge level; a star of the teacher's colour above an evaluation step where
  Welch's test against Random gives p < 0.05 (as in the paper's Figures 11-17); dotted vertical
  lines at forgetting-student resets.
* :func:`training_returns`: the training episodes' returns, averaged per run over windows of steps
  (1/60 of the longest run) and then over seeds, mean ± standard error.
* :func:`return_heatmaps`: the final evaluation's return on each test task, mean over seeds, over
  the test grid (test task positions); a dot marks tasks most seeds master (return > 230).

The radar chart is in :mod:`.radar`, the curriculum figures in :mod:`.curriculum`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from protocol.benchmark import STUMP_TRACKS, SUCCESS_THRESHOLD

from .analysis import Analysis, Population
from .labels import BASELINE, ek_label, experiment_label, teacher_colour, teacher_label
from .model import POOLED, Run
from .stats import describe, significant


@dataclass(frozen=True)
class FigureFile:
    path: Path
    title: str
    caption: str
    kind: str


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def safe_name(*parts: str) -> str:
    text = "_".join(p.replace(POOLED, "all") for p in parts)
    return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in text)


def step_axis(max_step: float) -> tuple[float, str]:
    if max_step >= 1_000_000:
        return 1e6, "steps (millions)"
    if max_step >= 10_000:
        return 1e3, "steps (thousands)"
    return 1.0, "steps"


def _variant_title(experiment: str, variant: str) -> str:
    return experiment_label(experiment) + ("" if variant == POOLED else f" — {variant}")


def _panels(plt: Any, n: int, width: float = 5.0, height: float = 3.8) -> tuple[Any, list[Any]]:
    fig, axes = plt.subplots(1, n, figsize=(width * n, height), squeeze=False)
    return fig, list(axes[0])


def _level_populations(analysis: Analysis, experiment: str, variant: str, ek: str) -> list[tuple[Population, bool]]:
    out = []
    for teacher in analysis.teachers(experiment):
        pop, borrowed = analysis.cell(experiment, variant, ek, teacher)
        if pop is not None and pop.runs:
            out.append((pop, borrowed))
    return out


def _with_curves(pops: list[tuple[Population, bool]]) -> list[tuple[Population, bool]]:
    return [(pop, borrowed) for pop, borrowed in pops if pop.curve]


def save(fig: Any, plt: Any, path: Path, dpi: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------------- curves
def mastery_curves(analysis: Analysis, experiment: str, variant: str, out: Path, dpi: int) -> FigureFile | None:
    eks = [ek for ek in analysis.eks(experiment) if _with_curves(_level_populations(analysis, experiment, variant, ek))]
    if not eks:
        return None
    plt = pyplot()
    fig, axes = _panels(plt, len(eks))
    max_step = max((p.step for pop in analysis.populations.values() if pop.key.experiment == experiment
                    for p in pop.curve), default=1)
    scale, xlabel = step_axis(max_step)
    for ax, ek in zip(axes, eks):
        pops = _with_curves(_level_populations(analysis, experiment, variant, ek))
        top = 0.0
        for pop, borrowed in pops:
            steps = np.array([p.step for p in pop.curve], dtype=float) / scale
            mean = np.array([p.stats.mean for p in pop.curve])
            se = np.array([p.stats.se if p.stats.se is not None else 0.0 for p in pop.curve])
            colour = teacher_colour(pop.key.teacher)
            label = teacher_label(pop.key.teacher) + (" (other level)" if borrowed else "") + f" (n={len(pop.runs)})"
            ax.plot(steps, mean, color=colour, ls="--" if borrowed else "-", marker="o", ms=2.5, lw=1.4, label=label)
            ax.fill_between(steps, mean - se, mean + se, color=colour, alpha=0.2, lw=0)
            top = max(top, float(np.max(mean + se)) if mean.size else 0.0)
        top = max(top, 5.0)
        row = 0
        for pop, _ in pops:
            if pop.key.teacher == BASELINE:
                continue
            stars = [p.step / scale for p in pop.curve if significant(p.p_vs_random)]
            if stars:
                row += 1
                ax.scatter(stars, [top * (1 + 0.06 * row)] * len(stars), marker="*", s=30,
                           color=teacher_colour(pop.key.teacher), zorder=3)
        resets = sorted({s for pop, _ in pops for r in pop.runs for s in r.resets})
        for s in resets:
            ax.axvline(s / scale, color="black", ls=":", lw=0.8)
        ax.set_ylim(-0.02 * top, top * (1 + 0.06 * (row + 1.5)))
        ax.set_xlim(0, max_step / scale * 1.03)
        _style_panel(ax, f"{_variant_title(experiment, variant)}, {ek_label(ek)}", xlabel, "% test tasks mastered")
    fig.tight_layout()
    path = save(fig, plt, out / f"curves_{safe_name(experiment, variant)}.png", dpi)
    return FigureFile(path, f"% mastered over training: {_variant_title(experiment, variant)}",
                      "Mean over seeds ± standard error of the mean. Stars of a teacher's colour: Welch's t-test "
                      "against Random at that evaluation gives p < 0.05. Dotted lines: student resets.", "curves")


def _style_panel(ax: Any, title: str, xlabel: str, ylabel: str) -> None:
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")


def _binned_returns(run: Run, width: int) -> dict[int, float]:
    if run.episode_steps.size == 0:
        return {}
    bins = run.episode_steps // width
    out = {}
    for b in np.unique(bins):
        out[int(b)] = float(np.mean(run.episode_returns[bins == b]))
    return out


def training_returns(analysis: Analysis, experiment: str, variant: str, out: Path, dpi: int) -> FigureFile | None:
    eks = [ek for ek in analysis.eks(experiment)
           if any(pop.key.variant == variant and any(r.episodes for r in pop.runs)
                  for pop, _ in _level_populations(analysis, experiment, variant, ek))]
    if not eks:
        return None
    max_step = max(int(r.episode_steps.max()) for r in analysis.runs
                   if r.experiment == experiment and r.episode_steps.size)
    width = max(1, math.ceil((max_step + 1) / 60))
    scale, xlabel = step_axis(max_step)
    plt = pyplot()
    fig, axes = _panels(plt, len(eks))
    for ax, ek in zip(axes, eks):
        for pop, borrowed in _level_populations(analysis, experiment, variant, ek):
            per_run = [_binned_returns(r, width) for r in pop.runs]
            bins = sorted({b for d in per_run for b in d})
            if not bins:
                continue
            stats = [describe([d[b] for d in per_run if b in d]) for b in bins]
            x = (np.array(bins, dtype=float) + 0.5) * width / scale
            mean = np.array([s.mean for s in stats])
            se = np.array([s.se if s.se is not None else 0.0 for s in stats])
            colour = teacher_colour(pop.key.teacher)
            ax.plot(x, mean, color=colour, ls="--" if borrowed else "-", lw=1.3, label=teacher_label(pop.key.teacher))
            ax.fill_between(x, mean - se, mean + se, color=colour, alpha=0.2, lw=0)
        ax.axhline(SUCCESS_THRESHOLD, color="black", ls=":", lw=0.8)
        _style_panel(ax, f"{_variant_title(experiment, variant)}, {ek_label(ek)}", xlabel, "training episode return")
    fig.tight_layout()
    path = save(fig, plt, out / f"training_returns_{safe_name(experiment, variant)}.png", dpi)
    return FigureFile(path, f"Training returns: {_variant_title(experiment, variant)}",
                      f"Mean return of the training episodes ending in each window of {width:,} steps, per run, "
                      f"then mean over seeds ± standard error. Dotted line: the mastery return ({SUCCESS_THRESHOLD:g}).",
                      "training")


# ----------------------------------------------------------------------------------- heatmaps
def _grid_layout(tasks: Sequence[dict[str, float]], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray] | None:
    xs = sorted({t[names[0]] for t in tasks})
    ys = sorted({t[names[1]] for t in tasks})
    if len(xs) * len(ys) != len(tasks):
        return None
    return np.array(xs), np.array(ys)


def _edges(centres: np.ndarray) -> np.ndarray:
    if centres.size == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mid = (centres[1:] + centres[:-1]) / 2
    return np.concatenate([[centres[0] - (mid[0] - centres[0])], mid, [centres[-1] + (centres[-1] - mid[-1])]])


def final_returns(pop: Population, at_step: int | None) -> tuple[list[dict[str, float]], np.ndarray] | None:
    """Test tasks and the (runs, tasks) array of final-evaluation returns of the runs that have them."""
    rows, tasks = [], None
    for run in pop.runs:
        e = run.eval_at(at_step)
        if e is None or e.returns is None or not run.test_tasks or len(e.returns) != len(run.test_tasks):
            continue
        if tasks is None:
            tasks = run.test_tasks
        if run.test_tasks == tasks:
            rows.append(e.returns)
    return (tasks, np.array(rows)) if rows else None


def return_heatmaps(analysis: Analysis, experiment: str, variant: str, ek: str, out: Path, dpi: int) -> FigureFile | None:
    panels = []
    for pop, _ in _level_populations(analysis, experiment, variant, ek):
        if pop.key.ek != ek:  # a borrowed Random: its heatmap is on its own level's figure
            continue
        data = final_returns(pop, analysis.at_step)
        if data is not None and len(data[0][0]) >= 2:
            panels.append((pop, *data))
    if not panels:
        return None
    plt = pyplot()
    n = len(panels)
    cols = min(n, 4)
    fig, axes = plt.subplots(math.ceil(n / cols), cols, figsize=(3.4 * cols + 1.2, 3.3 * math.ceil(n / cols) + 0.4),
                             squeeze=False, layout="constrained")
    flat = list(axes.flat)
    all_returns = np.concatenate([r.ravel() for _, _, r in panels])
    low, high = STUMP_TRACKS.reward_range
    vmin, vmax = min(float(all_returns.min()), low), max(float(all_returns.max()), high)
    mesh = None
    for ax, (pop, tasks, returns) in zip(flat, panels):
        names = list(tasks[0])[:2]
        mean = returns.mean(axis=0)
        mastered = (returns > SUCCESS_THRESHOLD).mean(axis=0) >= 0.5
        layout = _grid_layout(tasks, names)
        px = np.array([t[names[0]] for t in tasks])
        py = np.array([t[names[1]] for t in tasks])
        if layout is not None:
            xs, ys = layout
            grid = np.full((len(ys), len(xs)), np.nan)
            for value, x, y in zip(mean, px, py):
                grid[np.searchsorted(ys, y), np.searchsorted(xs, x)] = value
            mesh = ax.pcolormesh(_edges(xs), _edges(ys), grid, cmap="RdYlGn", vmin=vmin, vmax=vmax)
        else:
            mesh = ax.scatter(px, py, c=mean, cmap="RdYlGn", vmin=vmin, vmax=vmax, s=40)
        ax.scatter(px[mastered], py[mastered], s=6, color="black")
        pct = 100.0 * float(np.mean(returns > SUCCESS_THRESHOLD))
        ax.set_title(f"{teacher_label(pop.key.teacher)} (n={len(returns)}): {pct:.0f}% mastered", fontsize=9)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
    for ax in flat[n:]:
        ax.axis("off")
    fig.colorbar(mesh, ax=flat[:n], shrink=0.8, label="test return (mean over seeds)")
    fig.suptitle(f"Final test returns: {_variant_title(experiment, variant)}, {ek_label(ek)}", fontsize=10)
    path = save(fig, plt, out / f"test_returns_{safe_name(experiment, variant, ek)}.png", dpi)
    return FigureFile(path, f"Final test returns: {_variant_title(experiment, variant)}, {ek_label(ek)}",
                      "Return of the last evaluation on each test task, mean over seeds; a black dot marks the tasks "
                      f"at least half the seeds master (return > {SUCCESS_THRESHOLD:g}). Panel titles give the share "
                      "of (seed, task) pairs mastered.", "heatmap")
