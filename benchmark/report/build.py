"""Building a report: load the runs, analyse them, draw the figures, write the three files.

:func:`build_report` writes into ``options.out`` (default ``<first path>/report``):
``report.md`` (figures linked from ``figures/``), ``report.html`` (self-contained) and
``report.json`` (every number: runs and how far they got, every population's per-evaluation and
final statistics with their tests against Random, every table, the paper comparison, the figures).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from .analysis import Analysis, steps_summary
from .compare import compare_with_paper, comparison_table
from .curriculum import curriculum_gif, curriculum_grid, selected_runs
from .document import Block, Bullets, Heading, Paragraph, runs_table
from .figures import FigureFile, mastery_curves, return_heatmaps, training_returns
from .html import render_html
from .labels import ek_label, experiment_label
from .loading import load_runs
from .markdown import render_markdown
from .model import POOLED, ReportError
from .radar import radar, radar_axes
from .stats import ALPHA, DDOF
from .tables import Table, all_tables

TITLE = "TeachMyAgent benchmark report"
CURRICULUM_MODES = ("first", "all", "none")


@dataclass
class ReportOptions:
    out: Path | None = None
    experiment: str | None = None
    at_step: int | None = None
    compare_paper: bool = False
    paper_cells: list[Any] | None = None
    curriculum: str = "first"
    figures: bool = True
    dpi: int = 100


@dataclass
class ReportResult:
    out: Path
    markdown: Path
    html: Path
    json: Path
    figures: list[FigureFile] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)


METHOD = [
    f"std: sample standard deviation over seeds (ddof={DDOF}); se: std / sqrt(n); both undefined for one seed.",
    f"Significance: two-sided Welch's t-test (unequal variances) between seed populations, p < {ALPHA}.",
    "Final value of a run: its last evaluation (or the last at or before `--at-step`); unfinished runs count "
    "with the evaluations they have.",
    "Random uses no expert knowledge: where it did not run at a level, its runs at another level are the baseline.",
    "Experiments with several variants are also pooled over variants (`all`), which is what their tables use.",
]


FIGURE_KINDS = ("curves", "radar", "training", "heatmap", "curriculum")


def _figures(analysis: Analysis, options: ReportOptions,
             fig_dir: Path) -> tuple[dict[str, list[FigureFile]], dict[str, list[str]]]:
    """The figures by kind, and notes by kind on figures that could not be drawn."""
    out: dict[str, list[FigureFile]] = {k: [] for k in FIGURE_KINDS}
    notes: dict[str, list[str]] = {k: [] for k in FIGURE_KINDS}
    dpi = options.dpi
    for e in analysis.experiments():
        variants = analysis.variants(e) + ([POOLED] if len(analysis.variants(e)) > 1 else [])
        for v in variants:
            for kind, draw in (("curves", mastery_curves), ("training", training_returns)):
                figure = draw(analysis, e, v, fig_dir, dpi)
                if figure is not None:
                    out[kind].append(figure)
        for ek in analysis.eks(e):
            figure = return_heatmaps(analysis, e, analysis.main_variant(e), ek, fig_dir, dpi)
            if figure is not None:
                out["heatmap"].append(figure)
    for ek in analysis.eks():
        figure = radar(analysis, ek, fig_dir, dpi)
        if figure is not None:
            out["radar"].append(figure)
        else:
            axes = radar_axes(analysis, ek)
            names = ", ".join(experiment_label(a) for a in axes) or "none"
            notes["radar"].append(f"No radar chart at {ek_label(ek)}: it needs at least 3 challenges (other than the "
                         f"original Stump Tracks) with a Random baseline above 0% there; found {len(axes)} ({names}).")
    for run in selected_runs(analysis.runs, options.curriculum):
        out["curriculum"].append(curriculum_grid(run, fig_dir, dpi))
        out["curriculum"].append(curriculum_gif(run, fig_dir, dpi))
    if options.curriculum != "none" and not out["curriculum"]:
        notes["curriculum"].append("No curriculum visualisation: no run has a curriculum record yet (one is written every "
                     "`monitor_every` steps).")
    return out, notes


def _blocks(paths: Sequence[str], loaded: Any, analysis: Analysis, tables: list[Table], comparison: Table | None,
            figures: dict[str, list[FigureFile]], notes: dict[str, list[str]], options: ReportOptions) -> list[Block]:
    counts = steps_summary(loaded.runs)
    blocks: list[Block] = [Heading(1, TITLE),
                           Paragraph(f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC} from "
                                     + ", ".join(f"`{p}`" for p in paths) + "."),
                           Paragraph(f"**{counts['runs']} runs**: {counts['finished']} finished, "
                                     f"{counts['in_progress']} in progress, {counts['interrupted']} interrupted, "
                                     f"{len(loaded.missing)} listed but not started; {counts['without_evaluation']} "
                                     "without any evaluation yet.")]
    for m in loaded.manifests:
        blocks.append(Paragraph(f"Benchmark run dir `{m['path']}`: profile `{m.get('profile')}`, experiments "
                                f"{', '.join(map(str, m.get('experiments') or [])) or '-'}, {m['n_runs']} runs."))
    if options.at_step is not None:
        blocks.append(Paragraph(f"Final values are taken at the last evaluation at or before step {options.at_step:,}."))
    blocks += [Heading(2, "Method"), Bullets(tuple(METHOD))]
    result_tables = [t for t in tables if t.meta.get("kind") != "pairwise"]
    blocks += [Heading(2, "Results"), *result_tables]
    if comparison is not None:
        blocks += [Heading(2, "Comparison with the paper"), comparison if comparison.rows else
                   Paragraph("No cell of ours has a counterpart among the paper's published cells.")]
    titles = {"curves": "% mastered over training", "radar": "Relative to Random",
              "training": "Training returns", "heatmap": "Final test returns", "curriculum": "Curricula"}
    for kind in FIGURE_KINDS:
        if figures[kind] or notes[kind]:
            blocks.append(Heading(2, titles[kind]))
            blocks += [Paragraph(n) for n in notes[kind]]
            blocks += figures[kind]
    pairwise = [t for t in tables if t.meta.get("kind") == "pairwise"]
    if pairwise:
        blocks += [Heading(2, "Pairwise tests"), *pairwise]
    blocks += [Heading(2, "Runs"), runs_table(loaded.runs, loaded.missing)]
    return blocks


def _clean(value: Any) -> Any:
    """JSON-safe: non-finite floats become null, tuples lists, paths strings."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _figure_list(figures: Iterable[FigureFile], out: Path) -> list[dict[str, str]]:
    return [{"kind": f.kind, "path": str(f.path.relative_to(out)), "title": f.title, "caption": f.caption}
            for f in figures]


def build_report(paths: Sequence[str | Path], options: ReportOptions | None = None) -> ReportResult:
    """Write the report of the runs under ``paths``; raise :class:`ReportError` on bad input."""
    options = options or ReportOptions()
    if not paths:
        raise ReportError("no run directory given")
    if options.curriculum not in CURRICULUM_MODES:
        raise ReportError(f"curriculum mode must be one of {', '.join(CURRICULUM_MODES)}")
    loaded = load_runs(paths, options.experiment)
    out = Path(options.out) if options.out is not None else Path(paths[0]) / "report"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ReportError(f"{out}: cannot create the output directory: {e.strerror or e}") from None
    analysis = Analysis(loaded.runs, options.at_step)
    tables = all_tables(analysis) if loaded.runs else []
    comparisons, comparison = None, None
    if options.compare_paper:
        try:
            comparisons = compare_with_paper(analysis, options.paper_cells)
        except ImportError as e:
            raise ReportError(f"--compare-paper: the paper's results are not available ({e})") from None
        comparison = comparison_table(comparisons)
    if options.figures and loaded.runs:
        figures, notes = _figures(analysis, options, out / "figures")
    else:
        figures, notes = {k: [] for k in FIGURE_KINDS}, {k: [] for k in FIGURE_KINDS}
    str_paths = [str(p) for p in paths]
    blocks = _blocks(str_paths, loaded, analysis, tables, comparison, figures, notes, options)
    all_figures = [f for fs in figures.values() for f in fs]
    warnings = [f"{r.run_id}: {w}" for r in loaded.runs for w in r.warnings]
    data = {
        "format": "tma-bench-report/1", "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(),
        "inputs": str_paths, "options": {"experiment": options.experiment, "at_step": options.at_step,
                                         "compare_paper": options.compare_paper, "curriculum": options.curriculum},
        "method": {"std_ddof": DDOF, "se": "std / sqrt(n)", "test": "welch_t_two_sided", "alpha": ALPHA,
                   "within_spread": "|ours - paper| <= max(our std, paper std)", "notes": METHOD},
        "manifests": loaded.manifests, "counts": {**steps_summary(loaded.runs), "not_started": len(loaded.missing)},
        "runs": [r.status() for r in loaded.runs],
        "not_started": [{"run_id": m.run_id, "path": str(m.path), "spec": m.spec} for m in loaded.missing],
        "populations": analysis.as_dict() if loaded.runs else [],
        "tables": [t.as_dict() for t in tables],
        "paper_comparison": [c.as_dict() for c in comparisons] if comparisons is not None else None,
        "figures": _figure_list(all_figures, out), "notes": [n for ns in notes.values() for n in ns], "warnings": warnings,
    }
    result = ReportResult(out, out / "report.md", out / "report.html", out / "report.json", all_figures, warnings, data)
    result.markdown.write_text(render_markdown(blocks, out))
    result.html.write_text(render_html(blocks, TITLE))
    result.json.write_text(json.dumps(_clean(data), indent=1))
    return result
