"""The thesis' three figures and a summary table, from a sweep's records.

Aggregation over the seeds of one parameterisation (failed runs are left out and counted):
* mean force above the threshold: pooled over every sample above it in every seed's run (the
  records keep the sum and the sum of squares, so mean and standard deviation are exact);
* count above the threshold: mean over the seeds of each run's count;
* execution time: mean over the seeds; a jammed run counts with the bound (--max-time), so the
  jammed fraction is reported beside it.
Reductions are relative to the baseline (no overlay) of the same seeds: (value / baseline − 1).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Tuple

from .contact import CONTACT_MODELS
from .parameters import AMPLITUDES, FREQUENCIES, PATTERNS

__all__ = ["aggregate", "best", "summary_markdown", "write_report", "THESIS", "FIGURES", "Cell"]

#: What the thesis reports as the best reduction (overlay-study.md): (pattern, place) → metric → %.
THESIS = {
    ("lissajous", "XZ"): {"mean": -10.0, "count": -55.0, "time": -28.0},
    ("spiral", "XZ"): {"count": -45.0, "time": -22.0},
    ("sine", "X"): {"count": -32.0, "time": -18.0},
}
THESIS_NOTE = ("Thesis: mean force above 30 N up to 10 % lower than the baseline (best overlays "
               "Lissajous XZ, spiral XZ, sine X, in that order); counts −55/−45/−32 %, time −28/−22/−18 %.")

#: file name → (metric, y label)
FIGURES = {"mean_force_above_threshold.png": ("mean", "mean |F| over samples > {t:g} N [N]"),
           "count_above_threshold.png": ("count", "samples > {t:g} N per run"),
           "execution_time.png": ("time", "execution time [s]")}


@dataclass
class Cell:
    """One parameterisation's runs, aggregated over seeds."""

    runs: int = 0
    failed: int = 0
    jammed: int = 0
    above: int = 0
    sum_above: float = 0.0
    sumsq_above: float = 0.0
    times: List[float] = field(default_factory=list)
    counts: List[int] = field(default_factory=list)

    def add(self, m: dict) -> None:
        if m["failed"]:
            self.failed += 1
            return
        self.runs += 1
        self.jammed += bool(m["jammed"])
        self.above += m["above"]
        self.sum_above += m["sum_above"]
        self.sumsq_above += m["sumsq_above"]
        self.times.append(m["time_s"])
        self.counts.append(m["above"])

    def value(self, metric: str) -> float:
        if metric == "mean":
            return self.sum_above / self.above if self.above else math.nan
        values = self.counts if metric == "count" else self.times
        return sum(values) / len(values) if values else math.nan

    def spread(self, metric: str) -> float:
        """Error bar: the pooled standard deviation of the force samples (mean), or the standard
        deviation over the seeds (count, time)."""
        if metric == "mean":
            if not self.above:
                return math.nan
            mean = self.sum_above / self.above
            return math.sqrt(max(self.sumsq_above / self.above - mean * mean, 0.0))
        values = self.counts if metric == "count" else self.times
        if len(values) < 2:
            return 0.0 if values else math.nan
        mean = sum(values) / len(values)
        return math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


Key = Tuple[str, str, float, float]      # pattern, place, frequency, amplitude ("none", "", 0, 0: baseline)


def aggregate(records: Iterable[dict]) -> Dict[Key, Cell]:
    cells: Dict[Key, Cell] = defaultdict(Cell)
    # In key order, so that sums (and the report) do not depend on the order runs finished in.
    for r in sorted(records, key=lambda r: r["key"]):
        s = r["spec"]
        cells[(s["pattern"], s["place"], s["frequency"], s["amplitude"])].add(r["metrics"])
    return dict(cells)


BASELINE_KEY: Key = ("none", "", 0.0, 0.0)
CENSORED_LABEL = "with jammed runs (censored: time and count are lower bounds)"


def _figure(cells, metric: str, label: str, title: str, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(PATTERNS.items())
    fig, axes = plt.subplots(len(rows), 3, figsize=(13, 10), sharex=True, sharey=True, squeeze=False)
    base = cells.get(BASELINE_KEY)
    colours = plt.get_cmap("viridis")(list(i / max(len(AMPLITUDES) - 1, 1) for i in range(len(AMPLITUDES))))
    for row, (pattern, places) in enumerate(rows):
        for col, place in enumerate(places):
            ax = axes[row][col]
            for amplitude, colour in zip(AMPLITUDES, colours):
                points = [(f, cells[(pattern, place, f, amplitude)]) for f in FREQUENCIES
                          if (pattern, place, f, amplitude) in cells]
                if not points:
                    continue
                offset = (amplitude - AMPLITUDES[len(AMPLITUDES) // 2]) * 0.12   # keep error bars apart
                ax.errorbar([f + offset for f, _ in points], [c.value(metric) for _, c in points],
                            yerr=[c.spread(metric) for _, c in points], color=colour, marker="o", ms=3,
                            lw=1, capsize=2, label=f"{amplitude:g} N")
                censored = [(f + offset, c.value(metric)) for f, c in points if c.jammed]
                if censored:
                    ax.scatter(*zip(*censored), marker="^", s=45, facecolors="none", edgecolors="black",
                               linewidths=1, zorder=5, label=CENSORED_LABEL)
            if base is not None and not math.isnan(base.value(metric)):
                value, spread = base.value(metric), base.spread(metric)
                ax.axhline(value, color="crimson", lw=1.2, ls="--" if not base.jammed else ":",
                           label="no overlay" + (f" ({base.jammed} jammed)" if base.jammed else ""))
                if spread and not math.isnan(spread):
                    ax.axhspan(value - spread, value + spread, color="crimson", alpha=0.08)
            ax.set_title(f"{pattern} {place}", fontsize=10)
            ax.set_xticks(FREQUENCIES)
            ax.grid(alpha=0.3)
            if row == len(rows) - 1:
                ax.set_xlabel("frequency [Hz]")
            if col == 0:
                ax.set_ylabel(label)
    legend = {}
    for ax in (a for line in axes for a in line):
        for h, l in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(l, h)
    handles, labels = list(legend.values()), list(legend)
    if handles:
        fig.legend(handles, labels, loc="upper right", bbox_to_anchor=(0.995, 0.955), ncol=len(handles), fontsize=8)
    fig.suptitle(title, x=0.02, y=0.99, ha="left", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.925))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _percent(value: float, base: float) -> float:
    return (value / base - 1.0) * 100.0 if base and not math.isnan(value) and not math.isnan(base) else math.nan


def _fmt(x: Optional[float], digits: int = 1, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:+.{digits}f}{unit}" if unit == " %" else f"{x:.{digits}f}{unit}"


def best(cells, pattern: str, place: str, metric: str, base: Cell):
    """(reduction %, frequency, amplitude, its Cell) of the parameterisation with the lowest value."""
    found = None
    for (p, q, f, a), cell in sorted(cells.items()):
        if (p, q) != (pattern, place):
            continue
        change = _percent(cell.value(metric), base.value(metric))
        if not math.isnan(change) and (found is None or change < found[0]):
            found = (change, f, a, cell)
    return found


def summary_markdown(cells, contact: str, setup_id: str, threshold: float, max_time: float,
                     sensor_filter: float = 0.0) -> str:
    total = sum(c.runs + c.failed for c in cells.values())
    failed = sum(c.failed for c in cells.values())
    jammed = sum(c.jammed for c in cells.values())
    model = CONTACT_MODELS.get(contact)
    lines = [f"# Overlay study: contact model `{contact}` (setup {setup_id})", ""]
    if model is not None:
        options = ", ".join(f"{k} = {v}" for k, v in model.scene_options.items()) or "none"
        lines.append(f"Contact model: {model.description} (scene options: {options}).")
    lines += [f"Force estimate: {'raw' if not sensor_filter else f'first-order filter, {sensor_filter * 1e3:g} ms'}; "
              "sampled once per 15 Hz step.", ""]
    lines.append(f"{total} runs, {jammed} jammed (not out within {max_time:g} s; counted with {max_time:g} s), "
                 f"{failed} failed (excluded).")
    base = cells.get(BASELINE_KEY)
    if base is None or not base.runs:
        lines += ["", "No baseline runs yet: no reductions to report.", ""]
        return "\n".join(lines)
    lines += ["", f"Baseline (no overlay, {base.runs} runs): mean |F| > {threshold:g} N = {_fmt(base.value('mean'))} N "
                  f"(σ {_fmt(base.spread('mean'))}), count = {_fmt(base.value('count'))}, "
                  f"time = {_fmt(base.value('time'), 2)} s, jammed {base.jammed}/{base.runs}.", "",
              "Best reduction against the baseline per overlay and place (the parameterisation that gives it "
              "in brackets), beside the thesis' numbers:", "",
              "| overlay | place | mean force > 30 N | thesis | count > 30 N | thesis | time | thesis |",
              "|---|---|---|---|---|---|---|---|"]
    ranking = []
    for pattern, places in PATTERNS.items():
        for place in places:
            thesis = THESIS.get((pattern, place), {})
            row = [pattern, place]
            for metric in ("mean", "count", "time"):
                found = best(cells, pattern, place, metric, base)
                row.append("–" if found is None else f"{_fmt(found[0], 1, ' %')} ({found[1]:g} Hz, {found[2]:g} N)"
                           + (f" †{found[3].jammed}" if found[3].jammed else ""))
                row.append(_fmt(thesis.get(metric), 0, " %") if metric in thesis else "")
                if metric == "count" and found is not None:
                    ranking.append((found[0], f"{pattern} {place}"))
            lines.append("| " + " | ".join(row) + " |")
    if jammed:
        lines += ["", f"† n: n of that parameterisation's runs jammed and count with the {max_time:g} s bound, so its "
                      "time and count are lower bounds (censored values)"
                      + (f"; the baseline's are too ({base.jammed} jammed runs)." if base.jammed else ".")]
    lines += ["", "Ranking by best count reduction: " + ", ".join(name for _, name in sorted(ranking)) + ".",
              "", THESIS_NOTE, ""]
    return "\n".join(lines)


def write_report(records: List[dict], out_dir: Path, contact: str, setup_id: str, threshold: float = 30.0,
                 max_time: float = 20.0, sensor_filter: float = 0.0, noise: bool = True,
                 variant: str = "") -> str:
    """Write the three figures and summary.md into ``out_dir`` (with ``noise``, the section on
    noise and selection too: noise_report); returns the Markdown."""
    out_dir = Path(out_dir)
    cells = aggregate(records)
    titles = {"mean": "Mean force magnitude above threshold", "count": "Samples above threshold",
              "time": "Task execution time"}
    for name, (metric, label) in FIGURES.items():
        _figure(cells, metric, label.format(t=threshold),
                f"{titles[metric]} — contact model '{contact}'"
                f"{f', force filter {sensor_filter * 1e3:g} ms' if sensor_filter else ''} (mean ± σ; red: no overlay; △: with jammed runs)", out_dir / name)
    text = summary_markdown(cells, contact, setup_id, threshold, max_time, sensor_filter)
    if noise:
        from .noise_report import write_section

        text += "\n" + write_section(records, out_dir, f"Noise and selection — {variant or contact}")
    (out_dir / "summary.md").write_text(text)
    return text
