"""Learning curves of training runs: the mean return and the extracted fraction over the last
100 finished episodes, against timesteps (each steps every environment of a run).

    python -m iiwa_envs.curves runs/hinted runs/plain --out curves.png     # runs side by side

``python -m iiwa_envs.train`` draws its own run's curve as DIR/learning_curve.png when it stops.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["read_episodes", "trailing_mean", "plot", "main"]

WINDOW = 100          # episodes, as the trainer's best-policy criterion (skrl's) averages


def read_episodes(episodes_csv: str) -> Dict[str, np.ndarray]:
    """A run's episodes.csv as arrays: timestep, return, extracted (0/1)."""
    if not os.path.isfile(episodes_csv):
        raise FileNotFoundError(f"no episodes.csv at {episodes_csv!r}: is it a training run's directory?")
    with open(episodes_csv) as f:
        rows = list(csv.DictReader(f))
    return {"timestep": np.array([int(r["timestep"]) for r in rows], dtype=int),
            "return": np.array([float(r["return"]) for r in rows]),
            "extracted": np.array([float(r["extracted"]) for r in rows])}


def trailing_mean(values: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Element i: the mean of values[max(0, i − window + 1) … i]."""
    c = np.concatenate([[0.0], np.cumsum(values, dtype=float)])
    i = np.arange(1, len(values) + 1)
    n = np.minimum(i, window)
    return (c[i] - c[i - n]) / n


def plot(runs: Sequence[Tuple[str, str]], png: str, title: Optional[str] = None, window: int = WINDOW) -> bool:
    """Draw ``runs`` ((label, episodes.csv) pairs) into ``png``; False when no run has a finished
    episode. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = [(label, read_episodes(path)) for label, path in runs]
    if not any(len(d["timestep"]) for _, d in data):
        return False
    single = len(data) == 1
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for k, (label, d) in enumerate(data):
        if not len(d["timestep"]):
            continue
        colour = f"C{k}"
        if single:
            top.plot(d["timestep"], d["return"], ".", ms=2, alpha=0.25, color=colour, label="episode")
        top.plot(d["timestep"], trailing_mean(d["return"], window), color=colour,
                 label=f"mean of the last {window}" if single else label)
        bottom.plot(d["timestep"], 100 * trailing_mean(d["extracted"], window), color=colour, label=label)
    top.set_ylabel("episode return")
    top.legend(loc="upper left", fontsize=8)
    bottom.set_ylabel(f"extracted, last {window} (%)")
    bottom.set_ylim(-2, 102)
    bottom.set_xlabel("timestep (each steps every environment of the run)")
    if title:
        top.set_title(title, fontsize=10)
    for axis in (top, bottom):
        axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(f"{png}.part.png", dpi=110)
    plt.close(figure)
    os.replace(f"{png}.part.png", png)
    return True


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m iiwa_envs.curves", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", metavar="RUN", help="training run directories (or LABEL=DIR)")
    p.add_argument("--out", required=True, metavar="PNG")
    p.add_argument("--title")
    p.add_argument("--window", type=int, default=WINDOW, help="episodes in the trailing mean (default %(default)s)")
    args = p.parse_args(argv)
    if args.window < 1:
        p.error("--window must be ≥ 1")
    runs = []
    for given in args.runs:
        label, equals, path = given.partition("=")
        if not equals:
            label, path = os.path.basename(os.path.normpath(given)), given
        runs.append((label, os.path.join(path, "episodes.csv")))
    try:
        drawn = plot(runs, args.out, args.title, args.window)
    except FileNotFoundError as error:
        p.error(str(error))
    if not drawn:
        print("no finished episode in these runs: nothing to draw", file=sys.stderr)
        return 1
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
