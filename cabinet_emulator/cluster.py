"""The Dask side of cabinet_emulator.executor: a client, its tasks as concurrent.futures futures, and
the source of packages the workers cannot import sent to them. Imports distributed (the "dask" extra).

Why the source is sent rather than installed or put on the workers' path: workers started bare on
any machine (``dask worker ADDRESS``) then need only the installed distribution, no shared
file system and no copy of the checkout; and they run exactly the caller's version of the code,
never a stale copy found on their own path. Why tasks travel as pickled bytes: the scheduler
unpickles every task graph, so a function it cannot import fails there, before any worker sees
it ("Error during deserialization of the task graph"); wrapped in executor.run_pickled, a task
names only installed code.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import hashlib
import importlib
import importlib.util
import io
import logging
import pickle
import sys
import threading
import uuid
import zipfile
from pathlib import Path
from typing import Dict, Iterator, Sequence, Tuple

import cloudpickle
from distributed import Client, WorkerPlugin

from .executor import Executor, NoWorkers, run_pickled

__all__ = ["dask_executor", "ShippedSources", "ClusterLost"]


class ClusterLost(cf.BrokenExecutor):
    """The connection to the scheduler is gone: no task of this client can finish."""


#: On a worker: plugin name → the directory its current sources were unpacked to.
_UNPACKED: Dict[str, str] = {}


class ShippedSources(WorkerPlugin):
    """Puts the source of ``packages`` (dotted names, importable where the plugin is made) on each
    worker's import path, replacing a copy an earlier client sent and any module imported from it."""

    def __init__(self, packages: Sequence[str]):
        self.packages = tuple(packages)
        self.name = "libiiwa-sources:" + ",".join(self.packages)
        self.archive, self.digest = _archive(self.packages)

    def setup(self, worker) -> None:
        target = Path(worker.local_directory) / f"sources-{self.digest[:16]}"
        if not target.exists():
            staging = target.with_name(target.name + f".{uuid.uuid4().hex}")
            with zipfile.ZipFile(io.BytesIO(self.archive)) as archive:
                archive.extractall(staging)
            staging.rename(target)
        previous = _UNPACKED.get(self.name)
        if previous in sys.path:
            sys.path.remove(previous)
        tops = {name.split(".")[0] for name in self.packages}
        for module in [m for m in sys.modules if m.split(".")[0] in tops]:
            del sys.modules[module]
        sys.path.insert(0, str(target))
        _UNPACKED[self.name] = str(target)
        importlib.invalidate_caches()


def _archive(packages: Sequence[str]) -> Tuple[bytes, str]:
    """A zip of the packages' files as their import root lays them out, and its content hash."""
    files: Dict[str, bytes] = {}
    for name in packages:
        spec = importlib.util.find_spec(name)
        if spec is None or not (spec.submodule_search_locations or spec.origin):
            raise ModuleNotFoundError(f"{name} is not importable here: there is no source to send to the workers")
        parts = name.split(".")
        if spec.submodule_search_locations:
            directories = [Path(p) for p in spec.submodule_search_locations]
            root = directories[0].parents[len(parts) - 1]
            for directory in directories:
                for path in sorted(directory.rglob("*")):
                    if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
                        files[path.relative_to(root).as_posix()] = path.read_bytes()
        else:
            origin = Path(spec.origin)
            root = origin.parents[len(parts) - 1]
            files[origin.relative_to(root).as_posix()] = origin.read_bytes()
        for depth in range(1, len(parts)):        # regular parent packages (a namespace has none)
            init = root.joinpath(*parts[:depth], "__init__.py")
            if init.exists():
                files[init.relative_to(root).as_posix()] = init.read_bytes()
    digest = hashlib.sha256()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for arcname in sorted(files):
            digest.update(arcname.encode() + b"\0" + files[arcname] + b"\0")
            archive.writestr(zipfile.ZipInfo(arcname, date_time=(1980, 1, 1, 0, 0, 0)), files[arcname])
    return buffer.getvalue(), digest.hexdigest()


class _Tasks(cf.Executor):
    """A distributed Client as a concurrent.futures executor whose tasks go through run_pickled."""

    def __init__(self, client: Client):
        self._client = client
        self._tasks: Dict[cf.Future, object] = {}
        self._lock = threading.Lock()

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        blob = cloudpickle.dumps((fn, args, kwargs))
        task = self._client.submit(run_pickled, blob, pure=False,
                                   key=f"{getattr(fn, '__name__', 'task')}-{uuid.uuid4().hex}")
        future: cf.Future = cf.Future()
        with self._lock:
            self._tasks[future] = task
        future.add_done_callback(self._forget)
        task.add_done_callback(functools.partial(self._settle, future))
        return future

    def _settle(self, future: cf.Future, task) -> None:
        if future.done():
            return
        try:
            if task.status == "finished":
                outcome = task.result()
                if outcome[0] == "returned":
                    future.set_result(outcome[1])
                else:
                    future.set_exception(_reraised(*outcome[1:]))
            elif task.status == "cancelled":
                if self._client.status != "running":
                    future.set_exception(ClusterLost(f"lost the connection to the Dask scheduler "
                                                     f"{self._client.scheduler.address}"))
                else:
                    future.set_exception(cf.CancelledError(f"task {task.key} was cancelled on the cluster"))
            else:
                future.set_exception(task.exception())    # e.g. KilledWorker
        except cf.InvalidStateError:       # cancelled meanwhile
            pass
        except Exception as error:         # fetching the result failed
            with contextlib.suppress(cf.InvalidStateError):
                future.set_exception(error)

    def _forget(self, future: cf.Future) -> None:
        with self._lock:
            task = self._tasks.pop(future, None)
        if task is not None and future.cancelled():
            with contextlib.suppress(Exception):
                self._client.cancel([task])

    def cancel_all(self) -> None:
        with self._lock:
            tasks = list(self._tasks.values())
        if tasks:
            with contextlib.suppress(Exception):
                self._client.cancel(tasks)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if cancel_futures:
            self.cancel_all()


def _reraised(payload, text: str) -> BaseException:
    if payload is not None:
        with contextlib.suppress(Exception):
            return pickle.loads(payload)
    return RuntimeError(f"a task raised on a worker:\n{text}")


@contextlib.contextmanager
def dask_executor(address: str, packages: Sequence[str], worker_timeout: float) -> Iterator[Executor]:
    try:
        client = Client(address, timeout=worker_timeout)
    except (OSError, TimeoutError) as error:
        raise ConnectionError(f"cannot reach the Dask scheduler at {address}: {error}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=worker_timeout)
        except TimeoutError:
            raise NoWorkers(f"no Dask worker joined {address} within {worker_timeout:g} s; start some with "
                            f"`dask worker {address}`") from None
        if packages:
            client.register_plugin(ShippedSources(packages))
        tasks = _Tasks(client)
        executor = Executor(tasks, f"the Dask cluster at {address}",
                            worker_count=lambda: client.scheduler_info(n_workers=0)["n_workers"],
                            worker_timeout=worker_timeout, terminate=tasks.cancel_all)
        try:
            yield executor
        finally:
            tasks.cancel_all()
    finally:
        _close(client)


def _close(client: Client) -> None:
    # With the scheduler gone, closing cancels the client's reconnection attempt, which distributed
    # logs as an error with a traceback; the caller reports the lost connection in one line instead.
    lost = client.status != "running"
    quiet = logging.getLogger("distributed.client")
    level = quiet.level
    if lost:
        quiet.setLevel(logging.CRITICAL)
    try:
        client.close()
    finally:
        quiet.setLevel(level)
