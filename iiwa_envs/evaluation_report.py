"""What an evaluation's records say, as a table (markdown and CSV) and heat maps: completion over
friction × gap per policy (in the spirit of the thesis' figure 6.6) and over the orientation grid
(figures 7.7-7.11), with unreachable orientations shown as such, never left out."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Dict, List, Sequence

import numpy as np

from .evaluation import Tally, tally

__all__ = ["write_report", "CSV_FIELDS"]

CSV_FIELDS = ("policy", "env_id", "friction", "gap_mm", "cells", "episodes", "skipped", "extracted", "completion",
              "mean_steps_extracted", "force_stops", "motion_errors", "step_limit", "peak_force_n")


def _percent(t: Tally) -> str:
    return "–" if t.episodes == 0 else f"{100 * t.completion:.0f}"


def _steps(t: Tally) -> str:
    return "–" if t.extracted == 0 else f"{t.mean_steps_extracted:.1f}"


def _number(value: float):
    return "" if isinstance(value, float) and math.isnan(value) else (round(value, 4) if isinstance(value, float) else value)


def reachability_map(records: List[dict], polar: Sequence[float], azimuth: Sequence[float]) -> List[str]:
    """One text row per polar angle: '#' an orientation with an episode in every cell, 'w' skipped
    in every cell (unreachable), '+' skipped in some cells only."""
    by_orientation = tally(records, ("polar", "azimuth"))
    rows = []
    for p in polar:
        row = ""
        for a in azimuth:
            t = by_orientation.get((p, a))
            row += " " if t is None else "w" if t.skipped == t.cells else "+" if t.skipped else "#"
        rows.append(f"{p:5g}   {row}")
    return rows


def write_report(out: Path, records: List[dict], policies: Dict[str, str], polar: Sequence[float],
                 azimuth: Sequence[float], gaps: Sequence[str], frictions: Sequence[str], description: List[str],
                 figures: bool = True) -> Dict[str, Dict[str, object]]:
    """Write completion.csv, completion.md and (``figures``) the heat maps; return per policy its
    overall Tally and the orientations skipped in every one of its cells."""
    cells = tally(records, ("policy", "friction", "gap_mm"))
    by_policy = tally(records, ("policy",))
    by_orientation = tally(records, ("policy", "polar", "azimuth"))
    with open(out / "completion.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_FIELDS)
        for label, env_id in policies.items():
            for mu in frictions:
                for gap in gaps:
                    t = cells.get((label, mu, gap), Tally())
                    writer.writerow([label, env_id, mu, gap, t.cells, t.episodes, t.skipped, t.extracted,
                                     _number(t.completion), _number(t.mean_steps_extracted), t.force_stops,
                                     t.motion_errors, t.step_limit, round(t.peak_force, 2)])
    summary = {}
    lines = ["# Evaluation", "", *description, ""]
    orientations = len(polar) * len(azimuth)
    for label, env_id in policies.items():
        total = by_policy.get((label,), Tally())
        unreachable = [(p, a) for p in polar for a in azimuth
                       if (t := by_orientation.get((label, p, a))) is not None and t.cells and t.skipped == t.cells]
        summary[label] = {"tally": total, "unreachable": unreachable}
        lines += [f"## {label} ({env_id})", "",
                  f"Completion {total.extracted}/{total.episodes} = "
                  + ("–" if not total.episodes else f"{100 * total.completion:.1f} %")
                  + f" of the episodes run; {total.skipped} of {total.cells} cells skipped (unreachable), "
                  f"{len(unreachable)} of {orientations} orientations unreachable in every cell. "
                  f"Ended otherwise by: force stop {total.force_stops}, motion error {total.motion_errors}, "
                  f"step limit {total.step_limit}; peak flange force {total.peak_force:.1f} N.", ""]
        for title, cell_text in (("Completion ratio (%)", _percent), ("Mean steps of the extracted episodes", _steps)):
            lines += [f"{title}, friction (rows) × gap in mm (columns):", "",
                      "| μ \\ gap | " + " | ".join(gaps) + " | all |", "|---" * (len(gaps) + 2) + "|"]
            for mu in frictions:
                row_total = Tally()
                for r in records:
                    if r["policy"] == label and r["friction"] == mu:
                        row_total.add(r)
                lines.append(f"| {mu} | " + " | ".join(cell_text(cells.get((label, mu, g), Tally())) for g in gaps)
                             + f" | {cell_text(row_total)} |")
            column_totals = []
            for g in gaps:
                t = Tally()
                for r in records:
                    if r["policy"] == label and r["gap_mm"] == g:
                        t.add(r)
                column_totals.append(cell_text(t))
            lines += ["| all | " + " | ".join(column_totals) + f" | {cell_text(total)} |", ""]
    first = next(iter(policies))
    lines += ["## Reachability", "",
              f"Per orientation ({first}): `#` an episode in every cell, `w` unreachable (skipped in every "
              "cell), `+` skipped in some cells; rows polar angle, columns azimuth "
              f"{azimuth[0]:g}° … {azimuth[-1]:g}°.", "", "```",
              *reachability_map([r for r in records if r["policy"] == first], polar, azimuth), "```", ""]
    if figures:
        lines += ["![completion over friction × gap](completion_friction_gap.png)", "",
                  "![completion over the orientation grid](completion_orientations.png)", ""]
        if len(frictions) > 1:
            lines += ["![completion over the orientation grid, per friction](completion_orientations_by_friction.png)", ""]
    (out / "completion.md").write_text("\n".join(lines))
    if figures:
        _figures(out, records, policies, polar, azimuth, gaps, frictions, cells, by_orientation)
    return summary


def _figures(out, records, policies, polar, azimuth, gaps, frictions, cells, by_orientation) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    labels = list(policies)
    fig, axes = plt.subplots(1, len(labels), figsize=(1.2 + 0.75 * len(gaps) * len(labels) + 1.5, 0.45 * len(frictions) + 1.8),
                             squeeze=False, constrained_layout=True)
    for ax, label in zip(axes[0], labels):
        grid = np.array([[cells.get((label, mu, g), Tally()).completion for g in gaps] for mu in frictions])
        image = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis", vmin=0, vmax=1, origin="lower", aspect="auto")
        for i, mu in enumerate(frictions):
            for j, g in enumerate(gaps):
                t = cells.get((label, mu, g), Tally())
                text = "–" if t.episodes == 0 else f"{100 * t.completion:.0f}"
                ax.text(j, i, text, ha="center", va="center", fontsize=8,
                        color="black" if t.episodes and t.completion > 0.6 else "white")
        ax.set_xticks(range(len(gaps)), gaps)
        ax.set_yticks(range(len(frictions)), frictions)
        ax.set_xlabel("gap (mm)")
        ax.set_ylabel("friction coefficient")
        ax.set_title(f"{label}: completion (%)", fontsize=10)
    fig.colorbar(image, ax=axes[0].tolist(), label="completion ratio", shrink=0.9)
    fig.savefig(out / "completion_friction_gap.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(labels), figsize=(0.5 + 4.6 * len(labels) + 1.0, 4.2), squeeze=False,
                             constrained_layout=True)
    for ax, label in zip(axes[0], labels):
        image = _orientation_map(ax, lambda p, a: by_orientation.get((label, p, a)), polar, azimuth)
        ax.set_title(f"{label}: completion over gaps × frictions\n(grey: unreachable)", fontsize=10)
    fig.colorbar(image, ax=axes[0].tolist(), label="completion ratio", shrink=0.9)
    fig.savefig(out / "completion_orientations.png", dpi=110)
    plt.close(fig)
    if len(frictions) < 2:
        return
    # One map per friction (over the gaps), a row per policy: where on the grid friction bites.
    by_friction = tally(records, ("policy", "friction", "polar", "azimuth"))
    columns = min(len(frictions), 5)
    per_policy = math.ceil(len(frictions) / columns)
    fig, axes = plt.subplots(per_policy * len(labels), columns, figsize=(1.2 + 2.4 * columns, 0.6 + 2.2 * per_policy * len(labels)),
                             squeeze=False, sharex=True, sharey=True, constrained_layout=True)
    for ax in axes.ravel():
        ax.set_visible(False)
    for k, label in enumerate(labels):
        for n, mu in enumerate(frictions):
            ax = axes[k * per_policy + n // columns, n % columns]
            ax.set_visible(True)
            image = _orientation_map(ax, lambda p, a: by_friction.get((label, mu, p, a)), polar, azimuth, ticks=5)
            ax.set_title(f"{label}, μ = {mu}", fontsize=8)
            ax.set_xlabel("")
            ax.set_ylabel("")
    fig.supxlabel("azimuth (°)", fontsize=9)
    fig.supylabel("polar angle (°)", fontsize=9)
    fig.colorbar(image, ax=axes.ravel().tolist(), label="completion over the gaps; grey: unreachable", shrink=0.6)
    fig.savefig(out / "completion_orientations_by_friction.png", dpi=100)
    plt.close(fig)


def _orientation_map(ax, tally_at, polar, azimuth, ticks: int = 12):
    """Completion per orientation on ``ax`` (grey where every cell was skipped); the image."""
    grid = np.full((len(polar), len(azimuth)), np.nan)
    unreachable = np.zeros_like(grid, dtype=bool)
    for i, p in enumerate(polar):
        for j, a in enumerate(azimuth):
            t = tally_at(p, a)
            if t is None:
                continue
            if t.episodes:
                grid[i, j] = t.completion
            else:
                unreachable[i, j] = True
    # Cells by index, labelled with their angles: a grid given as a list need not be evenly spaced.
    ax.imshow(np.where(unreachable, 1.0, np.nan), cmap="Greys", vmin=0, vmax=4, origin="lower", aspect="auto")
    image = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis", vmin=0, vmax=1, origin="lower", aspect="auto")
    for axis, values in ((ax.xaxis, azimuth), (ax.yaxis, polar)):
        every = max(1, int(math.ceil(len(values) / ticks)))
        axis.set_ticks(range(0, len(values), every), [f"{v:g}" for v in values[::every]])
    ax.set_xlabel("azimuth (°)")
    ax.set_ylabel("polar angle (°)")
    return image
