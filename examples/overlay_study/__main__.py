"""Command line: run (or resume) the sweep, then write the figures and the summary.

    python -m examples.overlay_study --quick                      # a handful of runs, ~1 min
    python -m examples.overlay_study --workers 8                  # all 1355 runs on local processes
    python -m examples.overlay_study --scheduler tcp://host:8786  # on a Dask cluster
    python -m examples.overlay_study --report-only                # figures and table from the results

Results go to OUT/CONTACT[+filterNms]/{full,quick}/: runs.jsonl (one record per run, appended as runs
finish), setup.json (what the runs were made with), the three PNG figures and summary.md.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import logging
import os
import sys
from pathlib import Path
from typing import List, Optional

from cabinet_emulator.executor import NoWorkers

from .contact import CONTACT_MODELS, UnsupportedContactModel
from .confirm import confirmation_markdown
from .parameters import SEEDS, confirmation, full_sweep, quick_sweep
from .report import write_report
from .run import Setup
from .variability import PRESETS
from .sweep import RUNS_FILE, SetupMismatch, SweepBusy, load_records, sweep

#: How the thesis' "stiffness 3500, damping 250" is read: 250 as a viscous damping coefficient
#: [N·s/m] (the default), or as the rotational stiffness [Nm/rad] with the default damping ratio.
READINGS = {"viscous": {}, "rotational": {"rotational_stiffness": 250.0, "damping_coefficient": None}}


def _parser() -> argparse.ArgumentParser:
    models = "; ".join(f"{m.name}: {m.description}" for m in CONTACT_MODELS.values())
    p = argparse.ArgumentParser(prog="python -m examples.overlay_study",
                                description="The force-overlay study (thesis ch. 5.3) on the emulated iiwa.")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (default: the CPU count)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on this Dask scheduler instead of local processes")
    p.add_argument("--worker-timeout", type=float, default=60.0, metavar="SECONDS",
                   help="how long a Dask cluster may have no worker (at the start or later) before the sweep "
                        "stops with an error (default 60)")
    p.add_argument("--out", type=Path, default=Path("results/overlay_study"), help="output root directory")
    p.add_argument("--quick", action="store_true", help="a handful of parameterisations and the baseline, 1 seed")
    p.add_argument("--contact", default="rigid", choices=list(CONTACT_MODELS), metavar="MODEL",
                   help=f"contact model ({models})")
    p.add_argument("--sensor-filter", type=float, default=0.0, metavar="SECONDS",
                   help="time constant of a first-order filter on the robot's force estimate (default 0: raw)")
    p.add_argument("--variability", default="none", choices=list(PRESETS), metavar="PRESET",
                   help="run-to-run variability drawn per run, unpaired as on a robot ("
                        + "; ".join(f"{v.name}: {v.description}" for v in PRESETS.values()).replace("%", "%%") + ")")
    p.add_argument("--reading", default="viscous", choices=list(READINGS),
                   help="the thesis' 'damping 250': a viscous coefficient of 250 N·s/m (default), or "
                        "'rotational': rotational stiffness 250 Nm/rad with the default damping ratio 0.7")
    p.add_argument("--seeds", type=int, help=f"seeds per parameterisation (default {SEEDS}; quick: 1)")
    p.add_argument("--max-time", type=float, help="simulated seconds before a run counts as jammed "
                                                  f"(default {Setup.max_time:g})")
    p.add_argument("--report-only", action="store_true", help="only write the figures and summary from the results")
    p.add_argument("--confirm", metavar="NAME", help="instead of the sweep, run one parameterisation (e.g. "
                   "spiral-XZ-5Hz-4N) and the baseline on fresh seeds and compare them: the test of a sweep's best")
    p.add_argument("--confirm-runs", type=int, default=20, metavar="N", help="runs each for --confirm (default 20)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    seeds = args.seeds if args.seeds is not None else (1 if args.quick else SEEDS)
    max_time = args.max_time if args.max_time is not None else Setup.max_time
    if seeds < 1 or not max_time > 0 or not args.sensor_filter >= 0 or not args.worker_timeout > 0 \
            or args.confirm_runs < 2:
        print("--seeds must be ≥ 1, --max-time > 0, --sensor-filter ≥ 0, --worker-timeout > 0 and --confirm-runs ≥ 2",
              file=sys.stderr)
        return 2
    setup = Setup(contact=args.contact, sensor_filter=args.sensor_filter, max_time=max_time,
                  variability=args.variability, **READINGS[args.reading])
    variant = "+".join([args.contact] + ([f"filter{args.sensor_filter * 1e3:g}ms"] if args.sensor_filter else [])
                       + ([args.variability] if args.variability != "none" else [])
                       + (["rot250"] if args.reading == "rotational" else []))
    out_dir = args.out / variant / (f"confirm-{args.confirm}" if args.confirm else "quick" if args.quick else "full")
    try:
        setup_id = setup.id            # resolves the contact model: refuses one the emulator lacks
        if args.confirm:
            specs = confirmation(args.confirm, args.confirm_runs)
        elif not args.quick:
            specs = full_sweep(seeds)
        else:
            specs = quick_sweep(seeds)
        if not args.report_only:
            result = sweep(specs, setup, out_dir, workers=args.workers, scheduler=args.scheduler,
                           progress=not args.no_progress, worker_timeout=args.worker_timeout)
            print(f"{result['ran']} runs done, {result['skipped']} already in {out_dir / RUNS_FILE}"
                  + (f", {result['failed']} of them failed" if result["failed"] else "")
                  + (f", {len(result['errors'])} raised (rerun to retry)" if result["errors"] else ""))
    except KeyboardInterrupt:
        saved = len(load_records(out_dir / RUNS_FILE))
        print(f"\ninterrupted: {saved} runs saved in {out_dir / RUNS_FILE}; run the same command again to resume",
              file=sys.stderr)
        return 130
    except (UnsupportedContactModel, SetupMismatch, SweepBusy, NoWorkers, ConnectionError, cf.BrokenExecutor,
            ModuleNotFoundError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    records = [r for r in load_records(out_dir / RUNS_FILE) if r["setup"] == setup_id]
    if not records:
        print(f"no results in {out_dir / RUNS_FILE}", file=sys.stderr)
        return 1
    if args.confirm:
        text = confirmation_markdown(records, args.confirm)
        (out_dir / "confirm.md").write_text(text)
        print(text)
        return 0
    text = write_report(records, out_dir, args.contact, setup_id, setup.force_threshold, setup.max_time,
                        setup.sensor_filter, noise=not args.quick, variant=variant)
    print(text)
    print(f"figures and summary.md in {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
