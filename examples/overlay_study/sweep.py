"""Run many RunSpecs on an executor, streaming records to a JSON-lines file.

* Executor: cabinet_emulator.executor (local processes by default; a Dask cluster when given a
  scheduler address, with this package's source sent to the workers, which need only the
  installed distribution). Failed runs count as failures on the progress bar; a cluster with no
  worker left ends the sweep with NoWorkers after ``worker_timeout`` seconds.
* Every finished run is appended to ``runs.jsonl`` at once (one line, flushed), so an interrupted
  sweep loses only the runs in flight; the next sweep skips every key already in the file.
* The file belongs to one Setup (its fingerprint hash is in every record): records of another
  setup are refused rather than mixed.
* A run's numbers depend on its RunSpec and Setup only (seeds and variability draws are derived
  from the seed and run index, each run owns its emulator and manual clock), so any executor gives
  the same records.
"""

from __future__ import annotations

import json
import logging
import os
import traceback
from pathlib import Path
from typing import Callable, Iterable, List, Optional

from cabinet_emulator.executor import exclusive_folder, make_executor

from .parameters import RunSpec
from .run import Setup, run_one

__all__ = ["load_records", "sweep", "SetupMismatch", "SweepBusy", "PACKAGE"]

log = logging.getLogger("overlay_study")

RUNS_FILE = "runs.jsonl"
#: What a cluster's workers must import to run a RunSpec: this package, sent to them from here.
PACKAGE = __name__.rsplit(".", 1)[0]


class SweepBusy(RuntimeError):
    """Another sweep holds the results folder."""


class SetupMismatch(RuntimeError):
    """The results file holds runs of a different setup."""


def load_records(path: Path) -> List[dict]:
    """The records of a JSON-lines file; a torn last line (an interrupted write) is dropped from
    the file so that appending continues on a clean line."""
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        data = data[:data.rfind(b"\n") + 1]
        with open(path, "r+b") as f:
            f.truncate(len(data))
    records, seen = [], set()
    for line in data.decode().splitlines():
        if line.strip():
            record = json.loads(line)
            if record["key"] not in seen:   # runs are deterministic: a repeated key is the same run
                seen.add(record["key"])
                records.append(record)
    return records


def sweep(specs: Iterable[RunSpec], setup: Setup, out_dir: Path, workers: int = 2,
          scheduler: Optional[str] = None, progress: bool = True,
          on_record: Optional[Callable[[dict], None]] = None, worker_timeout: float = 60.0) -> dict:
    """Run every spec not yet in ``out_dir/runs.jsonl``; returns a summary of what happened.

    Local workers are spawned, not forked: a script that calls this must guard its entry point
    with ``if __name__ == "__main__":`` (the CLI does)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / RUNS_FILE
    with _exclusive(out_dir):
        return _sweep(specs, setup, out_dir, path, workers, scheduler, progress, on_record, worker_timeout)


def _exclusive(out_dir: Path):
    """One sweep per results folder at a time: a second one would run the same runs again."""
    return exclusive_folder(out_dir, lambda d: SweepBusy(f"another sweep is writing {d}; wait for it or use another --out"))


def _sweep(specs, setup, out_dir, path, workers, scheduler, progress, on_record, worker_timeout) -> dict:
    records = load_records(path)
    foreign = {r["setup"] for r in records} - {setup.id}
    if foreign:
        raise SetupMismatch(f"{path} holds runs of another setup ({', '.join(sorted(foreign))}, this one is "
                            f"{setup.id}); use another --out or remove the file")
    done = {r["key"] for r in records}
    todo = sorted({s.key: s for s in specs if s.key not in done}.values(), key=_order)
    summary = {"total": len(done) + len(todo), "skipped": len(done), "ran": 0, "failed": 0, "errors": []}
    _write_setup(out_dir, setup)
    if not todo:
        return summary
    with make_executor(workers, scheduler, packages=[PACKAGE], worker_timeout=worker_timeout) as executor, \
            open(path, "a", encoding="utf-8") as out:
        for spec, record, error in executor.map_unordered(run_one, todo, setup, done_before=len(done),
                                                          progress="overlay study" if progress else None,
                                                          failed=lambda r: bool(r["metrics"]["failed"])):
            if error is not None:
                log.error("run %s raised: %s", spec.key, "".join(traceback.format_exception_only(error)).strip())
                summary["errors"].append({"key": spec.key, "error": repr(error)})
                continue
            out.write(json.dumps(record, sort_keys=True) + "\n")
            out.flush()
            summary["ran"] += 1
            summary["failed"] += bool(record["metrics"]["failed"])
            if on_record is not None:
                on_record(record)
    return summary


def _order(spec: RunSpec):
    # Baselines first (the report needs them most), then a parameterisation's seeds together.
    return (not spec.is_baseline, spec.pattern, spec.place, spec.frequency, spec.amplitude, spec.seed)


def _write_setup(out_dir: Path, setup: Setup) -> None:
    text = json.dumps({"id": setup.id, **setup.fingerprint()}, indent=2, sort_keys=True) + "\n"
    target = out_dir / "setup.json"
    if not target.exists() or target.read_text() != text:
        tmp = out_dir / f".setup.json.{os.getpid()}"
        tmp.write_text(text)
        tmp.replace(target)
