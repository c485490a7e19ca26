"""The summary's section on noise and selection, and its figure (issue 17's two questions).

1. What does the thesis' design report when overlays do nothing? The null distribution of the
   best-of-30 "up to" reduction per place, simulated for run-to-run coefficients of variation of
   5-80 % (inference.null_sweeps), beside the thesis' values and this sweep's, and this sweep's
   own exact null (its runs reshuffled within seeds, inference.permutation_null).
2. What would it take to detect a real effect? Runs per parameterisation for 80 % power with the
   false-discovery rate held at 5 % over the 270 parameterisations (inference.runs_needed).

It needs the whole design (every parameterisation and the baseline for every seed, none failed);
every number comes from fixed random streams, so the section is the same each time it is written.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from .inference import (benjamini_hochberg, interpolate_crossing, null_sweeps, permutation_null, power, runs_needed,
                        t_two_sided_p)
from .parameters import PATTERNS, parameterisations

__all__ = ["FIGURE", "design_values", "sweep_facts", "thesis_null", "power_table", "write_section"]

FIGURE = "noise_and_power.png"
METRICS = ("count", "time", "mean")
LABELS = {"count": "count > 30 N", "time": "execution time", "mean": "mean force > 30 N"}
#: The thesis' three best places' "up to" reductions [%] (overlay-study.md), best first.
THESIS_TOP = {"count": (-55.0, -45.0, -32.0), "time": (-28.0, -22.0, -18.0), "mean": (-10.0,)}
THESIS_WORST_COUNT = 27.5          # % above the baseline count, the thesis' worst parameterisations
PLACES = [f"{pattern} {place}" for pattern, places in PATTERNS.items() for place in places]
CVS = tuple(round(0.05 * k, 2) for k in range(1, 17))          # 5 ... 80 %
RUNS = 5                          # the thesis: 5 runs per parameterisation and 5 baseline runs
EFFECTS = (0.10, 0.30)
TARGET_POWER = 0.8
FDR = 0.05
#: (design, CV) rows of the runs-needed table: paired as the emulator's seeded runs, unpaired as
#: a robot's.
POWER_ROWS = (("paired", 0.02), ("paired", 0.05), ("paired", 0.10),
              ("unpaired", 0.10), ("unpaired", 0.20), ("unpaired", 0.40), ("unpaired", 0.60))
CURVE_RUNS = (2, 3, 4, 5, 7, 10, 15, 20, 30, 50, 70, 100, 150, 200, 300, 500, 700, 1000)


def _stream(*key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(0x17_2023, spawn_key=key))


def design_values(records: List[dict]) -> Optional[Dict[str, np.ndarray]]:
    """Per metric, values[seed, cell] of the whole design (cell 0 the baseline, then every
    parameterisation place after place), and "above" (the samples above the threshold) as the
    mean force's weights; None unless every cell of every seed has a run that did not fail."""
    cells = {("none", "", 0.0, 0.0): 0}
    cells.update({(p.pattern, p.place, p.frequency, p.amplitude): i + 1 for i, p in enumerate(parameterisations())})
    seeds = sorted({r["spec"]["seed"] for r in records})
    if not seeds:
        return None
    index = {seed: k for k, seed in enumerate(seeds)}
    out = {name: np.full((len(seeds), len(cells)), np.nan) for name in ("count", "time", "sum", "above")}
    for r in records:
        s, m = r["spec"], r["metrics"]
        cell = cells.get((s["pattern"], s["place"], s["frequency"], s["amplitude"]))
        if cell is None or m["failed"]:
            continue
        k = index[s["seed"]]
        out["count"][k, cell], out["time"][k, cell] = m["above"], m["time_s"]
        out["sum"][k, cell], out["above"][k, cell] = m["sum_above"], m["above"]
    if any(np.isnan(v).any() for v in out.values()):
        return None
    return out


def _cell_values(values: Dict[str, np.ndarray], metric: str) -> np.ndarray:
    if metric == "mean":
        return values["sum"].sum(axis=0) / values["above"].sum(axis=0)
    return values[metric].mean(axis=0)


def _run_values(values: Dict[str, np.ndarray], metric: str) -> np.ndarray:
    if metric == "mean":
        with np.errstate(invalid="ignore", divide="ignore"):
            return values["sum"] / values["above"]
    return values[metric]


def sweep_facts(values: Dict[str, np.ndarray], sweeps: int = 2000) -> dict:
    """What this sweep shows: its run-to-run variability, its best reductions per place, and
    where they fall in its own permutation null."""
    seeds = values["count"].shape[0]
    facts: dict = {"seeds": seeds, "metrics": {}}
    logs = []
    for metric in METRICS:
        runs = _run_values(values, metric)
        within = np.sqrt(np.nanmean(np.nanvar(runs, axis=1, ddof=1) / np.nanmean(runs, axis=1) ** 2))
        across = np.sqrt(np.nanmean(np.nanvar(runs, axis=0, ddof=1) / np.nanmean(runs, axis=0) ** 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.log(runs[:, 1:] / runs[:, :1])
        cells = _cell_values(values, metric)
        change = (cells[1:] / cells[0] - 1.0) * 100.0
        best = change.reshape(len(PLACES), -1).min(axis=1)
        weights = values["above"] if metric == "mean" else None
        null = permutation_null(values["sum"] if metric == "mean" else values[metric], _stream(1, METRICS.index(metric)),
                                sweeps, weights=weights)
        ranked_null = null.ranked()[0]
        order = np.argsort(best)
        tests = _tests(runs) if metric != "mean" else {}
        facts["metrics"][metric] = {
            **tests,
            "baseline": float(cells[0]),
            "run_cv": float(within),                                        # within a seed, over its 271 runs
            "unpaired_cv": float(across),                                   # a cell's runs, over the seeds
            "paired_cv": float(np.nanstd(ratio, ddof=1)),                   # log ratio to the same seed's baseline
            "effective_cv": float(np.std(cells[1:], ddof=1) / np.mean(cells[1:]) * math.sqrt(seeds)),
            "best": {PLACES[i]: float(best[i]) for i in range(len(PLACES))},
            "top": [(PLACES[i], float(best[i])) for i in order[:3]],
            "worst": float(change.max()),
            "below": float((change < 0).mean()),
            "null_best_place": _quantiles(ranked_null[:, 0]),
            "null_place": _quantiles(null.best[0].ravel()),
            "p_best_place": float((ranked_null[:, 0] <= best[order[0]]).mean()),
        }
        logs.append(np.log(np.where(runs > 0, runs, np.nan)) - np.nanmean(np.log(np.where(runs > 0, runs, np.nan)),
                                                                           axis=1, keepdims=True))
    stacked = np.array([x.ravel() for x in logs])
    usable = np.all(np.isfinite(stacked), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):     # a metric that never varies: undefined
        facts["correlation"] = np.corrcoef(stacked[:, usable]).tolist()
    tops = [tuple(name for name, _ in facts["metrics"][m]["top"]) for m in METRICS]
    facts["same_top3_set"] = all(set(t) == set(tops[0]) for t in tops)
    return facts


def _tests(runs: np.ndarray) -> dict:
    """Every parameterisation against the baseline, two-sided t-tests on log values, held at FDR
    5 % (Benjamini-Hochberg): paired by seed, and unpaired; discoveries and the smallest p."""
    logs = np.log(np.maximum(runs, 0.5))         # (a count of 0 as half a sample)
    seeds = logs.shape[0]
    d = logs[:, 1:] - logs[:, :1]
    paired = t_two_sided_p(d.mean(axis=0) / (d.std(axis=0, ddof=1) / math.sqrt(seeds)), seeds - 1)
    base, own = logs[:, :1], logs[:, 1:]
    pooled = np.sqrt((base.var(axis=0, ddof=1) + own.var(axis=0, ddof=1)) / 2)
    unpaired = t_two_sided_p((own.mean(axis=0) - base.mean(axis=0)) / (pooled * math.sqrt(2 / seeds)), 2 * seeds - 2)
    names = [p.parameterisation for p in parameterisations()]
    out = {}
    for design, p in (("paired", paired), ("unpaired", unpaired)):
        found = benjamini_hochberg(p, FDR)
        out[f"{design}_discoveries"] = [names[i] for i in np.flatnonzero(found)]
        out[f"{design}_min_p"] = float(p.min())
    return out


def _quantiles(x: np.ndarray) -> dict:
    q = np.percentile(x, [5, 50, 95])
    return {"p5": float(q[0]), "median": float(q[1]), "p95": float(q[2])}


def thesis_null(correlation: Optional[Sequence[Sequence[float]]] = None, sweeps: int = 2000) -> dict:
    """The thesis' design (270 parameterisations of 5 unpaired runs, a 5-run baseline) without any
    overlay effect, over the CV grid: quantiles of a place's best and of the three best places,
    how often noise gives the thesis' three reductions or more, the share below the baseline, the
    largest increase; and how often all metrics rank the same three places best."""
    z = _stream(2).standard_normal((1, sweeps, 1 + 270, RUNS))
    grid = []
    for cv in CVS:
        sim = null_sweeps(None, [cv], sweeps, runs=RUNS, baseline_runs=RUNS, z=z)
        ranked = sim.ranked()[0]
        row = {"cv": cv, "place": _quantiles(sim.best[0].ravel()),
               "ranked": [_quantiles(ranked[:, k]) for k in range(3)],
               "practically_all_below": float((sim.below[0] >= 0.95).mean()),
               "worst_at_least_thesis": float((sim.worst[0] >= THESIS_WORST_COUNT).mean())}
        for metric in ("count", "time"):
            t = THESIS_TOP[metric]
            row[f"p_thesis_{metric}"] = float(np.all(ranked[:, :3] <= np.array(t), axis=1).mean())
        row["p_thesis_mean"] = float((ranked[:, 0] <= THESIS_TOP["mean"][0]).mean())
        grid.append(row)
    crossings = {metric: [interpolate_crossing(CVS, [row["ranked"][k]["median"] for row in grid], value)
                          for k, value in enumerate(values)] for metric, values in THESIS_TOP.items()}
    agreement = {}
    for name, matrix in (("independent", np.eye(3)), ("this sweep", correlation)):
        if matrix is None:
            continue
        matrix = _correlation_matrix(matrix)
        sim = null_sweeps(_stream(3), [0.3, 0.3, 0.3], sweeps, runs=RUNS, baseline_runs=RUNS,
                          correlation=np.asarray(matrix))
        three = sim.agreement()
        pair = type(sim)(sim.best[:2], sim.below[:2], sim.worst[:2]).agreement()
        agreement[name] = {"all three": three, "count and time": pair,
                           "correlation": np.asarray(matrix).round(3).tolist()}
    return {"grid": grid, "crossings": crossings, "agreement": agreement, "sweeps": sweeps}


def _correlation_matrix(matrix) -> np.ndarray:
    """A usable correlation matrix: undefined entries (a metric that did not vary) as 0, and
    eigenvalues kept positive so that a Cholesky factor exists (|ρ| = 1 becomes 1 − 1e-9)."""
    matrix = np.nan_to_num(np.asarray(matrix, dtype=np.float64), nan=0.0)
    np.fill_diagonal(matrix, 1.0)
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2)
    matrix = vectors @ np.diag(np.maximum(values, 1e-9)) @ vectors.T
    scale = np.sqrt(np.diag(matrix))
    return matrix / np.outer(scale, scale)


def power_table(extra_rows: Sequence = (), sweeps: int = 300) -> dict:
    """Runs per parameterisation (and baseline) for 80 % power at FDR 5 %, per (design, CV) row,
    effect and number of affected parameterisations (1, or the 30 of one place); and power curves."""
    rows = []
    for design, cv, *note in [(d, c) for d, c in POWER_ROWS] + [tuple(r) for r in extra_rows]:
        row = {"design": design, "cv": round(float(cv), 4), "note": note[0] if note else "", "runs": {}}
        for effect in EFFECTS:
            for affected in (1, 30):
                row["runs"][f"{effect:g}/{affected}"] = runs_needed(effect, cv, design == "paired", TARGET_POWER,
                                                                    affected, q=FDR, sweeps=sweeps, most=4000)
        row["power_at_thesis_runs"] = {f"{effect:g}": power(_stream(5), effect, cv, RUNS, design == "paired", q=FDR,
                                                            sweeps=sweeps)["power"] for effect in EFFECTS}
        rows.append(row)
    curves = []
    for design, cv in (("unpaired", 0.20), ("paired", 0.05)):
        for effect in EFFECTS:
            # (paired runs are simulated one by one: stop where the curve has long reached 1)
            runs = [n for n in CURVE_RUNS if design == "unpaired" or n <= 100]
            points = [power(_stream(4, n), effect, cv, n, design == "paired", affected=1, q=FDR,
                            sweeps=sweeps)["power"] for n in runs]
            curves.append({"design": design, "cv": cv, "effect": effect, "runs": runs, "power": points})
    return {"rows": rows, "curves": curves, "sweeps": sweeps}


def _pct(x: Optional[float], digits: int = 0) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:+.{digits}f} %"


def _cv(x: Optional[float]) -> str:
    return "beyond 80 %" if x is None else f"{x * 100:.0f} %"


def _markdown(facts: dict, null: dict, table: dict) -> str:
    m = facts["metrics"]
    lines = ["## Noise and selection (issue 17)", "",
             "### What this sweep's own runs say", "",
             f"Run-to-run variability (CVs; {facts['seeds']} seeds × 271 runs): within a seed (over its 271 runs: "
             "what the seed does not fix), unpaired (over the seeds, the runs of one parameterisation: what a test "
             "ignoring the seeds sees), paired (the log ratio of a run to its seed's baseline run), effective (what "
             "the comparison of a parameterisation's mean with the baseline's sees, from the spread of the 270 "
             "means); and the best reduction per place against its exact null (the same runs reshuffled within "
             "each seed):", "",
             "| metric | within a seed | unpaired | paired | effective | best place (its best) | null of the best place: median [5 %, 95 %] | P(null ≤ it) | three best places |",
             "|---|---|---|---|---|---|---|---|---|"]
    for metric in METRICS:
        f = m[metric]
        top = f["top"]
        q = f["null_best_place"]
        lines.append(f"| {LABELS[metric]} | {f['run_cv'] * 100:.1f} % | {f['unpaired_cv'] * 100:.1f} % | {f['paired_cv'] * 100:.1f} % | "
                     f"{f['effective_cv'] * 100:.1f} % | {top[0][0]} ({_pct(top[0][1], 1)}) | {_pct(q['median'], 1)} "
                     f"[{_pct(q['p5'], 1)}, {_pct(q['p95'], 1)}] | {f['p_best_place']:.2f} | "
                     + ", ".join(name for name, _ in top) + " |")
    lines += ["", "The same three places best for all three metrics: " + ("yes" if facts["same_top3_set"] else "no")
              + ". Correlation of a run's log metrics within a seed (count, time, mean force): "
              + ", ".join(f"{v:.2f}" for v in (facts["correlation"][0][1], facts["correlation"][0][2],
                                               facts["correlation"][1][2])) + " (count–time, count–force, time–force).",
              "", "Every parameterisation tested against the baseline (two-sided t-test on log values, FDR "
              f"{FDR * 100:.0f} % by Benjamini-Hochberg over the 270): "
              + "; ".join(f"{LABELS[metric]}: paired by seed {_found(m[metric]['paired_discoveries'])} "
                          f"(smallest p {m[metric]['paired_min_p']:.3f}), unpaired "
                          f"{_found(m[metric]['unpaired_discoveries'])} (smallest p {m[metric]['unpaired_min_p']:.3f})"
                          for metric in ("count", "time")) + ".",
              "", "### The thesis' design when overlays do nothing", "",
              f"Simulated sweeps ({null['sweeps']} per CV): 270 parameterisations × {RUNS} unpaired log-normal runs, "
              f"a {RUNS}-run baseline, no overlay effect. Median [5 %, 95 %] of the best of 30 of one place, and of "
              "the best, second and third place of 9; P(thesis): how often noise alone gives reductions at least "
              "as large as all three of the thesis' (count −55/−45/−32 %, time −28/−22/−18 %):", "",
              "| CV | a place's best of 30 | best place | second | third | P(thesis count) | P(thesis time) |",
              "|---|---|---|---|---|---|---|"]
    for row in null["grid"]:
        if round(row["cv"] * 100) % 10 and row["cv"] != 0.05:
            continue
        cells = [f"{row['cv'] * 100:.0f} %", _band(row["place"])] + [_band(r) for r in row["ranked"]]
        cells += [f"{row['p_thesis_count']:.2f}", f"{row['p_thesis_time']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    c = null["crossings"]
    below = np.mean([row["practically_all_below"] for row in null["grid"]])
    lines += ["", "The CV at which the null's median equals the thesis' value (best, second, third place): "
              f"count {', '.join(_cv(x) for x in c['count'])}; time {', '.join(_cv(x) for x in c['time'])}; "
              f"mean force {_cv(c['mean'][0])}. ",
              f"At least 95 % of the 270 parameterisations below the baseline (\"practically every\"): "
              f"{below * 100:.0f} % of null sweeps, at any CV (a high baseline draw lifts them all).", ""]
    for name, a in null["agreement"].items():
        lines.append(f"Same three best places for all three metrics, {name} metrics "
                     f"(correlation {a['correlation'][0][1]:.2f} / {a['correlation'][0][2]:.2f} / {a['correlation'][1][2]:.2f}): "
                     f"as a set {a['all three']['set'] * 100:.2f} %, in order {a['all three']['order'] * 100:.2f} %; "
                     f"count and time alone: {a['count and time']['set'] * 100:.1f} % / {a['count and time']['order'] * 100:.1f} %.")
    lines += ["", "### Runs needed to find a real effect", "",
              f"Runs per parameterisation (the baseline as many) for {TARGET_POWER * 100:.0f} % power, every "
              f"parameterisation tested against the baseline (two-sided t-test on log values) and the 270 p-values "
              f"held at a false-discovery rate of {FDR * 100:.0f} % (Benjamini-Hochberg); a true reduction of 10 % or "
              "30 % in one parameterisation, or in the 30 of one place. Paired: each run compared with its seed's "
              "baseline run (CV of that ratio); unpaired: independent runs (their CV).", "",
              "| design | CV | 10 %, 1 of 270 | 10 %, 30 of 270 | 30 %, 1 of 270 | 30 %, 30 of 270 |",
              "|---|---|---|---|---|---|"]
    for row in table["rows"]:
        runs = row["runs"]
        lines.append(f"| {row['design']} | {row['cv'] * 100:.1f} %{' (' + row['note'] + ')' if row['note'] else ''} | " + " | ".join(
            "> 4000" if runs[f"{e:g}/{a}"] is None else str(runs[f"{e:g}/{a}"]) for e in EFFECTS for a in (1, 30)) + " |")
    noted = [row for row in table["rows"] if row["note"]]
    if noted:
        lines += ["", f"With this sweep's variability, the thesis' {RUNS} runs per parameterisation find a true "
                      "10 % / 30 % reduction of one parameterisation with probability "
                  + "; ".join(f"{row['power_at_thesis_runs']['0.1']:.2f} / {row['power_at_thesis_runs']['0.3']:.2f} "
                              f"({row['design']}, {row['note'].replace('this sweep' + chr(39) + 's ', '')})"
                              for row in noted) + "."]
    lines.append("")
    return "\n".join(lines)


def _found(names: list) -> str:
    return "no discovery" if not names else f"{len(names)} discoveries ({', '.join(names[:5])}{', …' if len(names) > 5 else ''})"


def _band(q: dict) -> str:
    return f"{q['median']:+.0f} [{q['p5']:+.0f}, {q['p95']:+.0f}] %"


def _figure(facts: dict, null: dict, table: dict, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(16, 5.2))
    cv = np.array(CVS) * 100
    grid = null["grid"]
    for key, label, colour in (("place", "a place's best of 30", "tab:blue"), (0, "best of the 9 places", "tab:purple")):
        q = [row["place"] if key == "place" else row["ranked"][key] for row in grid]
        left.fill_between(cv, [x["p5"] for x in q], [x["p95"] for x in q], color=colour, alpha=0.15)
        left.plot(cv, [x["median"] for x in q], color=colour, lw=1.6, label=f"null: {label} (median, 5-95 %)")
    markers = {"count": "s", "time": "D", "mean": "o"}
    colours = {"count": "tab:red", "time": "tab:orange", "mean": "tab:gray"}
    for metric, values in THESIS_TOP.items():
        for k, value in enumerate(values):
            left.axhline(value, color=colours[metric], lw=0.9, ls=(0, (4, 3)), alpha=0.8)
            left.text(cv[-1] + 0.5, value, f"thesis {LABELS[metric].split(' >')[0]} #{k + 1}", fontsize=7,
                      va="center", color=colours[metric])
        f = facts["metrics"][metric]
        x = f["effective_cv"] * 100
        left.scatter([x] * len(f["best"]), list(f["best"].values()), marker=markers[metric], s=22,
                     facecolors="none", edgecolors=colours[metric], zorder=5, label=f"this sweep: {LABELS[metric]} (9 places)")
    left.set_xlabel("run-to-run CV of the metric [%] (this sweep: its effective CV)")
    left.set_ylabel("best reduction against the baseline [%]")
    left.set_title("Best-of-30 'up to' reduction with no overlay effect", fontsize=10)
    left.set_xlim(0, cv[-1] + 12)
    left.grid(alpha=0.3)
    left.legend(fontsize=7, loc="lower left")

    for key, label, colour in (("p_thesis_count", "count ≤ −55/−45/−32 %", "tab:red"),
                               ("p_thesis_time", "time ≤ −28/−22/−18 %", "tab:orange"),
                               ("practically_all_below", "≥ 95 % of 270 below the baseline", "tab:gray")):
        middle.plot(cv, [row[key] for row in grid], color=colour, marker="o", ms=3, label=label)
    middle.set_xlabel("run-to-run CV [%]")
    middle.set_ylabel("probability under the null")
    middle.set_ylim(0, 1)
    middle.set_title("How often noise alone gives the thesis' three best", fontsize=10)
    middle.grid(alpha=0.3)
    middle.legend(fontsize=7, loc="upper left")

    styles = {0.10: "-", 0.30: "--"}
    for curve in table["curves"]:
        right.plot(curve["runs"], curve["power"], ls=styles[curve["effect"]],
                   color="tab:green" if curve["design"] == "paired" else "tab:blue", marker="o", ms=3,
                   label=f"{curve['design']}, CV {curve['cv'] * 100:.0f} %, true reduction {curve['effect'] * 100:.0f} %")
    right.axhline(TARGET_POWER, color="gray", lw=0.8, ls=":")
    right.axvline(RUNS, color="crimson", lw=0.8, ls=":", label=f"the thesis: {RUNS} runs")
    right.set_xscale("log")
    right.set_xlabel("runs per parameterisation (baseline as many)")
    right.set_ylabel(f"power (one effect among 270, FDR {FDR * 100:.0f} %)")
    right.set_ylim(0, 1.02)
    right.set_title("Power to find a real effect", fontsize=10)
    right.grid(alpha=0.3, which="both")
    right.legend(fontsize=7, loc="lower right")
    fig.suptitle(title, x=0.01, ha="left", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_section(records: List[dict], out_dir: Path, title: str, sweeps: int = 2000,
                  power_sweeps: int = 300) -> str:
    """The section's Markdown (written to the summary by the caller), FIGURE and noise.json in
    ``out_dir``; a one-line note when the records are not the whole design."""
    values = design_values(records)
    if values is None:
        return ("## Noise and selection (issue 17)\n\nNeeds the whole design (every parameterisation and the "
                "baseline for every seed, none failed): run the full sweep.\n")
    facts = sweep_facts(values, sweeps)
    null = thesis_null(facts["correlation"], sweeps)
    extra = [("paired", facts["metrics"][m]["paired_cv"], f"this sweep's {LABELS[m]}") for m in ("count", "time")]
    extra += [("unpaired", facts["metrics"][m]["unpaired_cv"], f"this sweep's {LABELS[m]}") for m in ("count", "time")]
    table = power_table(extra, power_sweeps)
    out_dir = Path(out_dir)
    (out_dir / "noise.json").write_text(json.dumps({"sweep": facts, "thesis_null": null, "power": table},
                                                   indent=1, sort_keys=True) + "\n")
    _figure(facts, null, table, out_dir / FIGURE, title)
    return _markdown(facts, null, table) + f"\n![noise and power]({FIGURE})\n"
