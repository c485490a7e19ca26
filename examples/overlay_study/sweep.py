"""Run many RunSpecs on a concurrent.futures executor, streaming records to a JSON-lines file.

* Executor: local processes (ProcessPoolExecutor, ``workers``) by default; a dask.distributed
  cluster when given a scheduler address (``Client(address).get_executor()``). Both hand back
  concurrent.futures futures, so the rest does not care which one runs.
* Every finished run is appended to ``runs.jsonl`` at once (one line, flushed), so an interrupted
  sweep loses only the runs in flight; the next sweep skips every key already in the file.
* The file belongs to one Setup (its fingerprint hash is in every record): records of another
  setup are refused rather than mixed.
* A run's numbers depend on its RunSpec and Setup only (seeds are derived from the seed index,
  each run owns its emulator and manual clock), so any executor gives the same records.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import logging
import multiprocessing
import os
import traceback
from pathlib import Path
from typing import Callable, Iterable, List, Optional

try:                       # POSIX; elsewhere sweeps are not locked against each other
    import fcntl
except ImportError:        # pragma: no cover
    fcntl = None

from .parameters import RunSpec
from .run import Setup, run_one

__all__ = ["load_records", "sweep", "SetupMismatch", "make_executor"]

log = logging.getLogger("overlay_study")

RUNS_FILE = "runs.jsonl"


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


@contextlib.contextmanager
def make_executor(workers: int = 2, scheduler: Optional[str] = None):
    """A concurrent.futures executor: local processes, or a Dask cluster's executor."""
    if scheduler:
        from distributed import Client      # optional dependency: the "dask" extra

        with Client(scheduler) as client:
            # The workers import this package by name: run them from the repository root (or
            # with the repository on PYTHONPATH) and with the "study" dependencies installed.
            executor = client.get_executor(pure=False)
            try:
                yield executor
            finally:
                executor.shutdown(wait=False)
        return
    # spawn: no fork of a process that may already run threads (progress bar, Dask client);
    # every worker imports the emulator once and then runs many emulators one after the other.
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=max(1, int(workers)), mp_context=context) as executor:
        try:
            yield executor
        except BaseException:
            executor.shutdown(wait=False, cancel_futures=True)
            raise


def sweep(specs: Iterable[RunSpec], setup: Setup, out_dir: Path, workers: int = 2,
          scheduler: Optional[str] = None, progress: bool = True,
          on_record: Optional[Callable[[dict], None]] = None) -> dict:
    """Run every spec not yet in ``out_dir/runs.jsonl``; returns a summary of what happened.

    Local workers are spawned, not forked: a script that calls this must guard its entry point
    with ``if __name__ == "__main__":`` (the CLI does)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / RUNS_FILE
    with _exclusive(out_dir):
        return _sweep(specs, setup, out_dir, path, workers, scheduler, progress, on_record)


@contextlib.contextmanager
def _exclusive(out_dir: Path):
    """One sweep per results folder at a time: a second one would run the same runs again."""
    if fcntl is None:
        yield
        return
    with open(out_dir / ".lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepBusy(f"another sweep is writing {out_dir}; wait for it or use another --out") from None
        yield


def _sweep(specs, setup, out_dir, path, workers, scheduler, progress, on_record) -> dict:
    records = load_records(path)
    foreign = {r["setup"] for r in records} - {setup.id}
    if foreign:
        raise SetupMismatch(f"{path} holds runs of another setup ({', '.join(sorted(foreign))}, this one is "
                            f"{setup.id}); use another --out or remove the file")
    done = {r["key"] for r in records}
    todo = sorted({s.key: s for s in specs if s.key not in done}.values(), key=_order)
    summary = {"total": len(done) + len(todo), "skipped": len(done), "ran": 0, "errors": []}
    _write_setup(out_dir, setup)
    if not todo:
        return summary
    bar = _progress_bar(len(todo), len(done), progress)
    with make_executor(workers, scheduler) as executor, open(path, "a", encoding="utf-8") as out:
        futures = {executor.submit(run_one, spec, setup): spec for spec in todo}
        try:
            for future in cf.as_completed(futures):
                spec = futures[future]
                try:
                    record = future.result()
                except cf.BrokenExecutor:
                    raise               # the pool itself is gone: no run can finish
                except Exception as error:  # a bug in one run must not lose the others
                    log.error("run %s raised: %s", spec.key, "".join(traceback.format_exception_only(error)).strip())
                    summary["errors"].append({"key": spec.key, "error": repr(error)})
                else:
                    out.write(json.dumps(record, sort_keys=True) + "\n")
                    out.flush()
                    summary["ran"] += 1
                    if on_record is not None:
                        on_record(record)
                bar.update(1)
        except BaseException:
            for future in futures:
                future.cancel()
            raise
        finally:
            bar.close()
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


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(todo: int, skipped: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=todo, unit="run", smoothing=0.05, dynamic_ncols=True,
                desc=f"overlay study ({skipped} already done)" if skipped else "overlay study")
