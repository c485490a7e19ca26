"""Evaluate extraction policies over the thesis' grid of base orientations × gaps × frictions.

    python -m iiwa_envs.evaluate --policy runs/ppo/checkpoints/best_agent.pt --out eval/ppo
    python -m iiwa_envs.evaluate --policy baseline --out eval/quick --polar-step 30 --azimuth-step 30 \\
        --gaps 0.25,1 --frictions 0,0.5 --max-steps 40
    python -m iiwa_envs.evaluate --policy best_agent.pt --out eval/ppo --scheduler tcp://host:8786

Every cell (policy × orientation × gap × friction) is one episode of up to --max-steps steps (the
thesis: 100) and its completion is whether the cube came clear of the slot. A checkpoint is
compared with the thesis' baseline (full steps along the true direction) on the same cells unless
--no-baseline. Results go to OUT/episodes.jsonl as they come; a rerun with the same set-up skips
the cells already done. The table (OUT/completion.md, .csv) and heat maps (OUT/*.png) cover the
cells of this command's grid.

The grid: polar 0-180° in 10° steps × azimuth −90-90° in 5° steps has 19 × 37 = 703 points with
both ends of each range; the thesis counts 648 = 18 × 36, i.e. one end of each range left out, as
numpy's arange(0, 180, 10) × arange(−90, 90, 5) gives. That is the default (polar 180°, straight
down, and azimuth +90° left out); --closed-grid takes both ends (703). Orientations the arm cannot
reach are run as skipped cells, counted in every table, never dropped.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import traceback
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from .evaluation import (
    NoReachableOrientation, PolicySource, Setting, Setup, Task, axis_values, cell_key, orientation_grid,
    run_task,
)
from . import ENV_IDS
from .scenario import AZIMUTH_RANGE, FRICTIONS, GAPS, POLAR_RANGE

__all__ = ["main", "parser", "SetupMismatch"]

log = logging.getLogger("iiwa_envs.evaluate")
PACKAGES = ("libiiwa", "cabinet_emulator", "iiwa_envs")     # sent to a cluster's workers: this version


class SetupMismatch(ValueError):
    """The output folder holds an evaluation of another set-up or of another checkpoint."""


def _pair(text: str):
    try:
        low, high = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH, got {text!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low <= high):
        raise argparse.ArgumentTypeError(f"expected finite LOW ≤ HIGH, got {text!r}")
    return low, high


def _angles(text: str) -> List[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated angles in degrees, got {text!r}")
    return sorted(set(values))


def _settings(scale: float):
    def parse(text: str) -> List[Setting]:
        try:
            values = [Setting.parse(v.strip(), scale) for v in text.split(",")]
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None
        unique = []
        for v in values:
            if v not in unique:
                unique.append(v)
        return unique
    return parse


def _length_mm(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a length > 0 mm, got {text!r}")
    return value / 1000.0


def parser() -> argparse.ArgumentParser:
    from cabinet_emulator.cli import scene_option

    p = argparse.ArgumentParser(prog="python -m iiwa_envs.evaluate", description=__doc__,
                                epilog="See iiwa_envs/README.md, 'Evaluation'.",
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", action="append", required=True, metavar="CHECKPOINT|baseline",
                   help="a checkpoint written by python -m iiwa_envs.train, or 'baseline'; repeat to compare")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="results folder (created; reruns resume)")
    p.add_argument("--env", choices=ENV_IDS, help="the checkpoints' environment id (default: the one each was trained on)")
    p.add_argument("--no-baseline", action="store_true", help="do not add the baseline to a checkpoint's evaluation")
    p.add_argument("--max-steps", type=int, default=100, help="steps per episode (default %(default)s, the thesis')")
    p.add_argument("--seed", type=int, default=0, help="seeds every cell's episode (ranges and hints are drawn from it)")
    grid = p.add_argument_group("the orientation grid (degrees; see cabinet_emulator.slotted_base.opening_direction)")
    grid.add_argument("--polar-range", type=_pair, default=POLAR_RANGE, metavar="LOW,HIGH", help="default 0,180")
    grid.add_argument("--polar-step", type=float, default=10.0, help="default %(default)s")
    grid.add_argument("--azimuth-range", type=_pair, default=AZIMUTH_RANGE, metavar="LOW,HIGH",
                      help="default -90,90 (a negative one needs the =: --azimuth-range=-60,60)")
    grid.add_argument("--azimuth-step", type=float, default=5.0, help="default %(default)s")
    grid.add_argument("--closed-grid", action="store_true",
                      help="include both ends of each range (19 × 37 = 703 by default; without: 18 × 36 = 648, the thesis' count)")
    grid.add_argument("--polar", type=_angles, metavar="LIST", help="these polar angles instead of the range")
    grid.add_argument("--azimuth", type=_angles, metavar="LIST",
                      help="these azimuths instead of the range (a list that starts negative: --azimuth=-60,60)")
    setup = p.add_argument_group("the physical set-up")
    setup.add_argument("--gaps", type=_settings(1e-3), default=[Setting(g, g) for g in GAPS], metavar="LIST",
                       help="gaps in mm, each a value or LOW:HIGH drawn per episode (default: the thesis' 0,0.1,0.25,0.5,1)")
    setup.add_argument("--frictions", type=_settings(1.0), default=[Setting(f, f) for f in FRICTIONS], metavar="LIST",
                       help="friction coefficients, each a value or LOW:HIGH drawn per episode (default: the thesis' "
                            "0,0.05,0.1,0.15,0.2,0.25,0.5,0.75,1)")
    setup.add_argument("--base-length", type=_length_mm, metavar="MM", help="the slot's depth (default 100)")
    setup.add_argument("--object-length", type=_length_mm, metavar="MM", help="the part's length along the slot (default 20)")
    setup.add_argument("--cross-section", type=_length_mm, metavar="MM",
                       help="the part's square cross-section's edge (default 20); the slot's is this plus the gap")
    setup.add_argument("--scene-option", action="append", type=scene_option, default=[], metavar="KEY=VALUE",
                       help="any option of the extraction scene, SI units, as the daemon takes them (e.g. seat=0.65,0,0.5)")
    setup.add_argument("--no-overlay", action="store_true", help="without the 3 N, 7.5 Hz Lissajous overlay")
    setup.add_argument("--force-limit", type=float, default=60.0, metavar="N", help="the force stop per flange axis (default 60 N)")
    run = p.add_argument_group("where it runs")
    run.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: the CPU count; 0: this process)")
    run.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler (tcp://host:8786) instead of local processes")
    run.add_argument("--worker-timeout", type=float, default=60.0, metavar="S",
                     help="how long a cluster may have no worker before the run stops (default %(default)s s)")
    p.add_argument("--no-figures", action="store_true", help="tables only (figures need matplotlib)")
    return p


class Plan:
    """The cells of one command line, and the set-up they share."""

    def __init__(self, args: argparse.Namespace) -> None:
        closed = args.closed_grid
        self.polar = args.polar or axis_values(*args.polar_range, args.polar_step, closed)
        self.azimuth = args.azimuth or axis_values(*args.azimuth_range, args.azimuth_step, closed)
        self.orientations = orientation_grid(self.polar, self.azimuth)
        self.gaps, self.frictions = sorted(args.gaps), sorted(args.frictions)
        scene = dict(args.scene_option)
        for name, value in (("slot_length", args.base_length), ("cube_length", args.object_length),
                            ("cube_size", args.cross_section)):
            if value is not None:
                scene[name] = value
        from cabinet_emulator.slotted_base import EXTRACTION_DEFAULTS

        widest = max(g.high for g in self.gaps)
        if widest > scene.get("max_gap", EXTRACTION_DEFAULTS["max_gap"]):
            scene["max_gap"] = widest                  # walls sized for the widest gap asked for
        env_options = {"overlay": not args.no_overlay, "force_limit": float(args.force_limit)}
        self.setup = Setup(tuple(sorted(scene.items())), tuple(sorted(env_options.items())), args.max_steps, args.seed)

    def cells(self):
        return [(g, f) for f in self.frictions for g in self.gaps]

    def keys(self, label: str) -> List[str]:
        return [cell_key(label, p, a, g, f) for p, a in self.orientations for g, f in self.cells()]

    def describe(self, policies: Dict[str, str]) -> List[str]:
        count = len(self.orientations)
        relation = ""
        if len(self.polar) == 18 and len(self.azimuth) == 36:
            relation = " (the thesis' 648: one end of each range left out)"
        elif len(self.polar) == 19 and len(self.azimuth) == 37:
            relation = " (both ends of each range; the thesis counts 648 = 18 × 36)"
        fp = self.setup.fingerprint()
        return [f"- orientations: polar {_axis(self.polar)} × azimuth {_axis(self.azimuth)} = {count}{relation}",
                f"- gaps (mm): {', '.join(g.label(1000.0) for g in self.gaps)}; frictions: "
                f"{', '.join(f.label() for f in self.frictions)} (LOW:HIGH: drawn per episode)",
                f"- {len(self.cells()) * count} cells per policy, up to {self.setup.max_steps} steps each; seed {self.setup.seed}",
                f"- scene options (SI, beyond the defaults of cabinet_emulator.slotted_base): {fp['scene'] or 'none'}",
                f"- environment options: {fp['env_options']}",
                "- policies: " + ", ".join(f"{k} on {v}" for k, v in policies.items())]


def _axis(values: Sequence[float]) -> str:
    if len(values) > 2:
        steps = {round(b - a, 6) for a, b in zip(values, values[1:])}
        if len(steps) == 1:
            return f"{values[0]:g}…{values[-1]:g}° step {steps.pop():g}° ({len(values)})"
    return ", ".join(f"{v:g}" for v in values) + f"° ({len(values)})"


def _policies(args, parse_error) -> List[PolicySource]:
    from .policy import PolicyFileError

    sources: List[PolicySource] = []
    if len(set(args.policy)) < len(args.policy):
        parse_error("a --policy is given twice")
    for name in args.policy:
        if name == "baseline":
            source = PolicySource.baseline()
        else:
            try:
                source = PolicySource.from_file(name, args.env)
            except (FileNotFoundError, PolicyFileError) as error:
                parse_error(str(error))
            if any(s.label == source.label for s in sources):     # two files of one name: their paths
                source = PolicySource(name, source.env_id, source.checkpoint, source.digest)
        sources.append(source)
    if not args.no_baseline and all(s.label != "baseline" for s in sources):
        sources.append(PolicySource.baseline())
    return sources


def check_before_running(plan: Plan, sources: List[PolicySource]) -> None:
    """Before any worker starts: each policy fits its environment (observation size), the scene's
    options are valid, and at least one orientation of the grid can be reached."""
    import gymnasium

    import iiwa_envs  # noqa: F401
    from cabinet_emulator.seating import Unreachable

    envs = {}
    try:
        for source in sources:
            if source.env_id not in envs:
                envs[source.env_id] = gymnasium.make(source.env_id, scene=dict(plan.setup.scene),
                                                     **dict(plan.setup.env_options))
            if source.checkpoint is not None:                 # PolicyFileError on another observation size
                source.load().begin(envs[source.env_id])
        seating = next(iter(envs.values())).unwrapped.cell.seating
        first = None
        for polar, azimuth in plan.orientations:
            for gap in sorted({g.low for g in plan.gaps}):
                try:
                    seating.solve(polar, azimuth, None, gap, plan.frictions[0].low)
                    return
                except Unreachable as why:
                    first = first or f"at polar {polar:g}°, azimuth {azimuth:g}°: {why}"
        raise NoReachableOrientation(f"none of the {len(plan.orientations)} orientations of the grid can be reached "
                                     f"by the arm ({first}); see the reachability map in iiwa_envs/README.md")
    finally:
        for env in envs.values():
            env.close()


def load_records(path: Path) -> List[dict]:
    records = []
    if not path.exists():
        return records
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, 1):
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:     # a line cut short by a killed run: that cell runs again
                log.warning("%s:%d is not a complete record; its cell runs again", path, number)
    return records


def _configuration(out: Path, plan: Plan, sources: List[PolicySource]) -> dict:
    """The folder's configuration: this set-up, and every checkpoint evaluated in it (by digest).
    Refuses another set-up, or another file under a label already evaluated."""
    path = out / "config.json"
    config = {"setup": plan.setup.fingerprint(), "policies": {}}
    if path.exists():
        config = json.loads(path.read_text())
        if config["setup"] != plan.setup.fingerprint():
            raise SetupMismatch(f"{out} holds an evaluation of another set-up ({json.dumps(config['setup'])}); "
                                "use another --out, or remove that folder")
    for source in sources:
        known = config["policies"].get(source.label)
        if known is not None and known != source.identity():
            raise SetupMismatch(f"{out} holds an evaluation of another {source.label!r} ({known}); "
                                "use another --out, or remove that folder")
        config["policies"][source.label] = source.identity()
    temporary = path.with_suffix(".json.part")
    temporary.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    os.replace(temporary, path)
    return config


def _locked(out: Path):
    from cabinet_emulator.executor import exclusive_folder

    return exclusive_folder(out, lambda d: SetupMismatch(f"another evaluation is writing {d}; wait for it or use another --out"))


def _run(tasks: List[Task], workers: Optional[int], scheduler: Optional[str], worker_timeout: float,
         done_before: int, write) -> List[str]:
    """Run the tasks; ``write(records)`` as each finishes; return the errors of tasks that raised."""
    errors = []
    if workers == 0 and not scheduler:
        from cabinet_emulator.executor import Progress

        bar = Progress(len(tasks), "evaluation (orientations)", done_before)
        try:
            for task in tasks:
                write(run_task(task))
                bar.update()
        finally:
            bar.close()
        return errors
    from cabinet_emulator.executor import make_executor

    with make_executor(workers, scheduler, packages=PACKAGES, worker_timeout=worker_timeout) as executor:
        for task, records, error in executor.map_unordered(run_task, tasks, progress="evaluation (orientations)",
                                                           done_before=done_before):
            if error is not None:
                text = "".join(traceback.format_exception_only(error)).strip()
                errors.append(f"{task.policy.label} at polar {task.polar:g}°, azimuth {task.azimuth:g}°: {text}")
                log.error("%s", errors[-1])
                continue
            write(records)
    return errors


def evaluate(args: argparse.Namespace, parse_error, argv: Sequence[str] = ()) -> int:
    plan = Plan(args)
    if not plan.orientations:
        parse_error("the grid has no orientation")
    sources = _policies(args, parse_error)
    policies = {s.label: s.env_id for s in sources}
    check_before_running(plan, sources)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    path = out / "episodes.jsonl"
    with _locked(out):
        _configuration(out, plan, sources)
        records = load_records(path)
        done = {r["key"] for r in records}
        tasks = []
        for polar, azimuth in plan.orientations:
            for source in sources:
                cells = tuple((g, f) for g, f in plan.cells()
                              if cell_key(source.label, polar, azimuth, g, f) not in done)
                if cells:
                    tasks.append(Task(source, plan.setup, polar, azimuth, cells))
        wanted = {k for s in sources for k in plan.keys(s.label)}
        done_orientations = len(plan.orientations) * len(sources) - len(tasks)
        print(f"{len(wanted)} cells ({len(plan.orientations)} orientations × {len(plan.cells())} gap-friction cells"
              f" × {len(sources)} policies); {len(wanted & done)} already in {path}", file=sys.stderr)
        errors: List[str] = []
        if tasks:
            with open(path, "ab") as f:
                if f.tell():
                    with open(path, "rb") as tail:
                        tail.seek(-1, os.SEEK_END)
                        if tail.read(1) != b"\n":
                            f.write(b"\n")     # after a cut line: new records start on a line of their own
                def write(new: List[dict]) -> None:
                    for record in new:
                        f.write((json.dumps(record, sort_keys=True) + "\n").encode())
                    f.flush()
                    records.extend(new)

                try:
                    errors = _run(tasks, args.workers, args.scheduler, args.worker_timeout, done_orientations, write)
                except KeyboardInterrupt:
                    print(f"interrupted: what finished is in {path}; run the same command again to resume",
                          file=sys.stderr)
                    return 130
        latest = {}
        for record in records:
            if record["key"] in wanted:
                latest[record["key"]] = record
        from .evaluation_report import write_report

        figures = not args.no_figures
        if figures:
            try:
                import matplotlib  # noqa: F401
            except ImportError:
                print("matplotlib is not installed: tables only", file=sys.stderr)
                figures = False
        summary = write_report(out, list(latest.values()), policies, plan.polar, plan.azimuth,
                               [g.label(1000.0) for g in plan.gaps], [f.label() for f in plan.frictions],
                               [f"- written by: `python -m iiwa_envs.evaluate {' '.join(argv)}`", *plan.describe(policies)],
                               figures)
    for label, entry in summary.items():
        t = entry["tally"]
        ratio = "–" if not t.episodes else f"{100 * t.completion:.1f} %"
        steps = "–" if not t.extracted else f"{t.mean_steps_extracted:.1f}"
        print(f"{label}: completion {t.extracted}/{t.episodes} = {ratio}, mean steps of the extracted {steps}; "
              f"skipped {t.skipped} of {t.cells} cells ({len(entry['unreachable'])} of {len(plan.orientations)} "
              f"orientations unreachable)")
    print(f"table: {out / 'completion.md'}, {out / 'completion.csv'}")
    if errors:
        print(f"{len(errors)} orientation task(s) raised (their cells are missing; a rerun retries them):\n  "
              + "\n  ".join(errors[:10]), file=sys.stderr)
        return 1
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    from cabinet_emulator.executor import NoWorkers

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    p = parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = p.parse_args(argv)
    if args.max_steps < 1:
        p.error("--max-steps must be ≥ 1")
    if args.workers is not None and args.workers < 0:
        p.error("--workers must be ≥ 0")
    if not (math.isfinite(args.force_limit) and args.force_limit > 0):
        p.error("--force-limit must be > 0 N")
    try:
        return evaluate(args, p.error, argv)
    except ValueError as error:        # no reachable orientation, another set-up in OUT, a policy that
        print(f"error: {error}", file=sys.stderr)    # does not fit, a scene option the scene refuses
        return 2
    except (NoWorkers, ConnectionError) as error:    # a cluster gone or never there: what finished is kept
        print(f"error: {error}; run the same command again to resume", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
