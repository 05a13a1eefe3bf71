"""The radar chart of final performance relative to Random per challenge (the paper's Figures 1, 9).

One chart per expert-knowledge level; an axis per challenge (every experiment but the original
Stump Tracks) where Random's final mean is known and above 0.  A teacher's radius on an axis is its
final mean % mastered divided by Random's; Random is the dashed unit circle.  A red ``+`` on each
axis is the best teacher of the original Stump Tracks at the same level, relative to that
challenge's Random (the paper's upper-baseline marks).  Coloured stars beyond an axis's end name the
teachers significantly *above* Random there (Welch, p < 0.05), as in the paper.  Drawn only with
three axes or more; otherwise the report says why.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .analysis import Analysis
from .figures import FigureFile, pyplot, safe_name, save
from .labels import BASELINE, ORIGINAL, canonical_experiment, ek_label, experiment_label, teacher_colour, teacher_label


def radar_axes(analysis: Analysis, ek: str) -> list[str]:
    """The challenges a radar at ``ek`` can show: Random's final mean there is known and above 0."""
    out = []
    for e in analysis.experiments():
        if canonical_experiment(e) == ORIGINAL:
            continue
        base, _ = analysis.baseline(e, analysis.main_variant(e), ek)
        if base is not None and base.final_values and base.final.mean > 0 and ek in analysis.eks(e):
            out.append(e)
    return out


def radar(analysis: Analysis, ek: str, out: Path, dpi: int) -> FigureFile | None:
    axes_names = radar_axes(analysis, ek)
    if len(axes_names) < 3:
        return None
    plt = pyplot()
    angles = np.linspace(0, 2 * np.pi, len(axes_names), endpoint=False)
    fig = plt.figure(figsize=(6.2, 6.2))
    ax = fig.add_subplot(111, polar=True)
    base = {e: analysis.baseline(e, analysis.main_variant(e), ek)[0].final.mean for e in axes_names}
    teachers = [t for t in analysis.teachers() if t != BASELINE]
    rmax = 1.0
    stars: dict[str, list[str]] = {e: [] for e in axes_names}
    for teacher in teachers:
        ratios = []
        for e in axes_names:
            pop = analysis.get(e, analysis.main_variant(e), ek, teacher)
            ok = pop is not None and pop.final_values
            ratios.append(pop.final.mean / base[e] if ok else np.nan)
            if ok and pop.direction == "above":
                stars[e].append(teacher)
        ratios = np.array(ratios)
        if np.all(np.isnan(ratios)):
            continue
        rmax = max(rmax, float(np.nanmax(ratios)))
        closed_a, closed_r = np.append(angles, angles[0]), np.append(ratios, ratios[0])
        ax.plot(closed_a, closed_r, color=teacher_colour(teacher), lw=1.5, marker="o", ms=3,
                label=teacher_label(teacher))
    ring = np.linspace(0, 2 * np.pi, 200)
    ax.plot(ring, np.ones_like(ring), color=teacher_colour(BASELINE), ls="--", lw=1.2, label="Random (= 1)")
    original = [e for e in analysis.experiments() if canonical_experiment(e) == ORIGINAL]
    if original:
        means = [p.final.mean for p in analysis.populations.values() if p.key.experiment == original[0]
                 and p.key.variant == analysis.main_variant(original[0]) and p.key.ek == ek and p.final_values]
        if means:
            best = max(means)
            marks = [best / base[e] for e in axes_names]
            rmax = max(rmax, max(marks))
            ax.scatter(angles, marks, marker="+", s=80, color="red", zorder=4,
                       label="best on original Stump Tracks")
    most = max((len(v) for v in stars.values()), default=0)
    for angle, e in zip(angles, axes_names):
        for i, teacher in enumerate(stars[e]):
            ax.scatter([angle], [rmax * (1.1 + 0.08 * i)], marker="*", s=60, color=teacher_colour(teacher), zorder=5)
    ax.set_ylim(0, rmax * (1.1 + 0.08 * most))
    ax.set_xticks(angles)
    ax.set_xticklabels([experiment_label(e) for e in axes_names])
    ax.tick_params(axis="x", pad=14)
    ax.set_rlabel_position(180.0 / len(axes_names))
    ax.set_title(f"Relative to Random, {ek_label(ek)}", pad=24)
    ax.legend(loc="upper right", bbox_to_anchor=(1.35, 1.12), fontsize=7)
    fig.tight_layout()
    path = save(fig, plt, out / f"radar_{safe_name(ek)}.png", dpi)
    return FigureFile(path, f"Performance relative to Random, {ek_label(ek)}",
                      "Final mean % mastered of each teacher divided by Random's on the same challenge (Random = 1, "
                      "dashed). Red +: the best teacher on the original Stump Tracks at this level, relative to each "
                      "challenge's Random. Coloured stars outside an axis: teachers significantly above Random there "
                      "(Welch, p < 0.05).", "radar")
