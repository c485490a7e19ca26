"""A sweep's best parameterisation tested again on fresh runs (``--confirm NAME``).

The best of 270 parameterisations is selected on the sweep's own runs, so its reduction is biased
by the selection (noise_report); only runs that took no part in the selection measure it. This
runs the parameterisation and the baseline on seeds the sweep never used and compares them,
unpaired (as a robot's runs are) and paired by seed (as the emulator's seeded runs are).
"""

from __future__ import annotations

from typing import List

from .inference import compare

__all__ = ["confirmation_markdown"]

METRICS = (("above", "count > 30 N"), ("time_s", "execution time"))


def confirmation_markdown(records: List[dict], name: str) -> str:
    by_seed = {}
    for r in records:
        if r["metrics"]["failed"]:
            continue
        by_seed.setdefault(r["spec"]["seed"], {})["baseline" if r["spec"]["pattern"] == "none" else "overlay"] = r
    pairs = [v for _, v in sorted(by_seed.items()) if len(v) == 2]
    lines = [f"# Confirmation of {name} on fresh runs", "",
             f"{len(pairs)} seeds with both runs (failed runs left out), seeds "
             f"{min(by_seed) if by_seed else '–'}–{max(by_seed) if by_seed else '–'}, none of them in the sweep.", "",
             "| metric | baseline mean | overlay mean | change, unpaired [95 % CI] | p | change, paired by seed [95 % CI] | p |",
             "|---|---|---|---|---|---|---|"]
    if len(pairs) < 2:
        return "\n".join(lines[:3] + ["Too few runs to compare.", ""])
    for key, label in METRICS:
        base = [max(p["baseline"]["metrics"][key], 0.5) for p in pairs]     # a count of 0 as half a sample
        over = [max(p["overlay"]["metrics"][key], 0.5) for p in pairs]
        u, d = compare(base, over, paired=False), compare(base, over, paired=True)
        lines.append(f"| {label} | {sum(base) / len(base):.2f} | {sum(over) / len(over):.2f} | "
                     f"{u['change']:+.1f} % [{u['low']:+.1f}, {u['high']:+.1f}] | {u['p']:.3f} | "
                     f"{d['change']:+.1f} % [{d['low']:+.1f}, {d['high']:+.1f}] | {d['p']:.3f} |")
    lines += ["", "Changes are ratios of geometric means; the intervals are Student-t intervals on log values.", ""]
    return "\n".join(lines)
