"""Curriculum visualisations: the teacher's periodic non-exploratory samples over its task space.

Every ``curriculum`` record of a run's log (``monitor_every`` steps; 100 samples drawn from the
non-exploratory part of the teacher) becomes one panel of a PNG grid (at most 16 panels, evenly
spaced over the records, the first and last always among them) and one frame of an animated GIF (at
most 60 frames), each a scatter over the first two dimensions of the teacher's space with the
space's names and bounds (from the teacher config's ``space``; the samples' own range when the
space is unknown).  The previous record's samples stay as grey dots in a frame, to show the motion.
A run's samples are its own, so the figures are per run: by default the lowest seed of each group.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .figures import FigureFile, pyplot, safe_name, save
from .labels import ek_label, experiment_label, teacher_colour, teacher_label
from .model import Run

MAX_PANELS, MAX_FRAMES = 16, 60


def selected_runs(runs: Sequence[Run], mode: str) -> list[Run]:
    """``first``: per group the run of lowest seed that has records; ``all``: every run with records."""
    with_records = [r for r in runs if r.curriculum]
    if mode == "none":
        return []
    if mode == "all":
        return with_records
    chosen: dict[Any, Run] = {}
    for run in sorted(with_records, key=lambda r: (r.seed is None, r.seed if r.seed is not None else 0, r.run_id)):
        chosen.setdefault(run.key, run)
    return list(chosen.values())


def _axes_info(run: Run) -> tuple[list[str], list[tuple[float, float]]]:
    dim = run.curriculum[0].samples.shape[1]
    if run.space is not None and len(run.space.names) == dim:
        return list(run.space.names), list(zip(run.space.low, run.space.high))
    stacked = np.concatenate([c.samples for c in run.curriculum])
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    pad = np.where(high > low, (high - low) * 0.05, 0.5)
    return [f"dim {i}" for i in range(dim)], list(zip(low - pad, high + pad))


def _xy(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return samples[:, 0], (samples[:, 1] if samples.shape[1] > 1 else np.zeros(len(samples)))


def _spaced(n: int, most: int) -> list[int]:
    return list(range(n)) if n <= most else sorted(set(np.linspace(0, n - 1, most).round().astype(int).tolist()))


def _title(run: Run) -> str:
    return (f"{teacher_label(run.teacher)}, seed {run.seed}\n"
            f"{experiment_label(run.experiment)}, {ek_label(run.ek)}, {run.variant}")


def _style(ax: Any, names: list[str], bounds: list[tuple[float, float]]) -> None:
    ax.set_xlim(*bounds[0])
    ax.set_xlabel(names[0], fontsize=8)
    if len(names) > 1:
        ax.set_ylim(*bounds[1])
        ax.set_ylabel(names[1], fontsize=8)
    ax.tick_params(labelsize=7)


def curriculum_grid(run: Run, out: Path, dpi: int) -> FigureFile:
    plt = pyplot()
    names, bounds = _axes_info(run)
    picks = _spaced(len(run.curriculum), MAX_PANELS)
    cols = min(4, len(picks))
    rows = -(-len(picks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(max(2.8 * cols, 4.0), 2.6 * rows + 0.7), squeeze=False)
    flat = list(axes.flat)
    for ax, i in zip(flat, picks):
        record = run.curriculum[i]
        x, y = _xy(record.samples)
        ax.scatter(x, y, s=6, alpha=0.6, color=teacher_colour(run.teacher))
        ax.set_title(f"step {record.step:,}" + ("" if record.complete else " (incomplete)"), fontsize=8)
        _style(ax, names, bounds)
    for ax in flat[len(picks):]:
        ax.axis("off")
    fig.suptitle(f"Curriculum of {_title(run)}", fontsize=9)
    fig.tight_layout()
    path = save(fig, plt, out / f"curriculum_{safe_name(run.run_id)}.png", dpi)
    shown = "" if len(picks) == len(run.curriculum) else f" ({len(picks)} of {len(run.curriculum)} records shown)"
    return FigureFile(path, f"Curriculum of {run.run_id}",
                      f"Non-exploratory samples of the teacher at each curriculum record{shown}; axes are the "
                      "teacher's task space and bounds.", "curriculum")


def curriculum_gif(run: Run, out: Path, dpi: int, frame_ms: int = 500) -> FigureFile:
    from PIL import Image

    plt = pyplot()
    names, bounds = _axes_info(run)
    fig, ax = plt.subplots(figsize=(4.2, 3.8), dpi=dpi)
    frames = []
    picks = _spaced(len(run.curriculum), MAX_FRAMES)
    previous = None
    for i in picks:
        record = run.curriculum[i]
        ax.clear()
        if previous is not None:
            px, py = _xy(previous)
            ax.scatter(px, py, s=5, color="0.8")
        x, y = _xy(record.samples)
        ax.scatter(x, y, s=8, alpha=0.7, color=teacher_colour(run.teacher))
        _style(ax, names, bounds)
        ax.set_title(f"{teacher_label(run.teacher)} seed {run.seed}: step {record.step:,}", fontsize=9)
        fig.tight_layout()
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())
        frames.append(Image.fromarray(rgba[..., :3].copy()).convert("P", palette=Image.Palette.ADAPTIVE, colors=64))
        previous = record.samples
    plt.close(fig)
    path = out / f"curriculum_{safe_name(run.run_id)}.gif"
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=frame_ms, loop=0)
    return FigureFile(path, f"Curriculum of {run.run_id} (animated)",
                      "One frame per curriculum record; grey: the previous record's samples.", "curriculum_gif")
