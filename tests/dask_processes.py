"""A Dask cluster started the way the docs tell a user to: ``dask scheduler`` and ``dask worker`` as
separate processes, from the repository root, with nothing of the checkout on their import path
(only the installed distribution). The port is the OS's choice (``--port 0``, read back from a
scheduler file) so that tests never collide on 8786."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, List

import pytest

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT = 120.0     # s of wall time: only there so that a broken start-up fails instead of hanging


def _dask() -> str:
    script = Path(sys.executable).with_name("dask")
    found = str(script) if script.exists() else shutil.which("dask")
    if not found:
        pytest.skip("the dask command line is not installed (the 'dask' extra)")
    return found


def bare_environment() -> dict:
    """This process' environment without anything that would put the checkout on a path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class Cluster:
    address: str
    logs: Path
    processes: List[subprocess.Popen] = field(default_factory=list)

    def add_workers(self, count: int = 1) -> subprocess.Popen:
        """``dask worker ADDRESS --nworkers COUNT --nthreads 1``, its own process group (a nanny per worker)."""
        log = open(self.logs / f"worker{len(self.processes)}.log", "w")
        process = subprocess.Popen([_dask(), "worker", self.address, "--nworkers", str(count), "--nthreads", "1",
                                    "--no-dashboard"], cwd=ROOT, env=bare_environment(), stdout=log,
                                   stderr=subprocess.STDOUT, start_new_session=True)
        self.processes.append(process)
        return process

    def log_text(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()}" for p in sorted(self.logs.glob("*.log")))


def kill(process: subprocess.Popen, sig=signal.SIGKILL) -> None:
    """Signal a process started here and everything it started (its own process group)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, sig)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=30)


@contextlib.contextmanager
def dask_cluster(logs: Path, workers: int = 0) -> Iterator[Cluster]:
    """``dask scheduler`` (and, if ``workers``, one ``dask worker`` with that many processes)."""
    logs.mkdir(parents=True, exist_ok=True)
    info = logs / "scheduler.json"
    log = open(logs / "scheduler.log", "w")
    scheduler = subprocess.Popen([_dask(), "scheduler", "--port", "0", "--no-dashboard", "--scheduler-file",
                                  str(info)], cwd=ROOT, env=bare_environment(), stdout=log,
                                 stderr=subprocess.STDOUT, start_new_session=True)
    cluster = Cluster("", logs, [scheduler])
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while not cluster.address:
            with contextlib.suppress(FileNotFoundError, json.JSONDecodeError, KeyError):
                cluster.address = json.loads(info.read_text())["address"]
                break
            if scheduler.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"dask scheduler did not start:\n{cluster.log_text()}")
            time.sleep(0.1)
        if workers:
            cluster.add_workers(workers)
        yield cluster
    finally:
        for process in reversed(cluster.processes):
            kill(process, signal.SIGTERM)
            kill(process)
