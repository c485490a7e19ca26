"""Where many independent emulator runs execute: local processes by default, a Dask cluster when
given a scheduler address (DESIGN.md decision 8). The overlay study's sweep uses it, and so can any
batch of runs (an evaluation of a policy over many episodes).

    with make_executor(workers=2) as executor:              # or scheduler="tcp://host:8786"
        for item, result, error in executor.map_unordered(run, items, progress="runs"):
            ...

* ``submit`` gives concurrent.futures futures on either backend; ``map_unordered`` adds what a long
  batch needs: a progress bar that counts failures as failures, a bounded wait when a cluster has no
  worker left (NoWorkers), and cancellation of everything not yet finished when the caller stops
  (Ctrl-C included).
* Local: spawned worker processes (no fork of a process that may run threads). They ignore SIGINT,
  so Ctrl-C in a terminal reaches only the caller, which terminates them: one message, not a
  traceback per process.
* Dask: ``distributed`` is imported only then (the optional "dask" extra). Code the workers cannot
  import, such as a package run from a checkout rather than installed, is named in ``packages``;
  its source is sent to every worker at connect (and to workers that join later), so workers
  started bare with ``dask worker ADDRESS`` need nothing but the installed distribution, and always
  run the caller's version of that code (see cabinet_emulator.cluster).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import pickle
import signal
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence, Tuple

try:                       # POSIX; elsewhere a second job on the same folder is the user's care
    import fcntl
except ImportError:        # pragma: no cover
    fcntl = None

__all__ = ["make_executor", "Executor", "NoWorkers", "Progress", "run_pickled", "exclusive_folder"]

POLL = 1.0               # s between checks of a cluster's workers while nothing finishes


@contextlib.contextmanager
def exclusive_folder(folder, busy: Callable[[Path], Exception]):
    """One job per results folder at a time (a second would run the same runs again): raises
    ``busy(folder)`` at once if another process holds the folder."""
    folder = Path(folder)
    if fcntl is None:
        yield
        return
    with open(folder / ".lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise busy(folder) from None
        yield


class NoWorkers(RuntimeError):
    """The cluster has had no worker (or could not be reached) for longer than its timeout."""


class Executor(cf.Executor):
    """A concurrent.futures executor with a batch runner; see the module's docstring."""

    def __init__(self, inner: cf.Executor, describe: str, worker_count: Optional[Callable[[], int]] = None,
                 worker_timeout: float = 60.0, terminate: Optional[Callable[[], None]] = None):
        self._inner = inner
        self.describe = describe
        self._worker_count = worker_count
        self._worker_timeout = float(worker_timeout)
        self._terminate = terminate
        self._alone_since: Optional[float] = None

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        return self._inner.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._inner.shutdown(wait=wait, cancel_futures=cancel_futures)

    def map_unordered(self, fn: Callable, items: Iterable, *args, progress: Optional[str] = None,
                      failed: Optional[Callable[[Any], bool]] = None,
                      done_before: int = 0) -> Iterator[Tuple[Any, Any, Optional[BaseException]]]:
        """Run ``fn(item, *args)`` for every item; yield ``(item, result, None)`` or
        ``(item, None, error)`` as each finishes, in completion order.

        ``progress``: a bar's title (None: no bar); ``failed(result)`` says whether a result that
        did return is a failed run, so that the bar counts it with the ones that raised.
        Raises NoWorkers, cf.BrokenExecutor (a local worker died) or whatever interrupts the
        caller; what has not finished is cancelled first."""
        futures = {self.submit(fn, item, *args): item for item in items}
        bar = Progress(len(futures), progress, done_before)
        pending = set(futures)
        try:
            while pending:
                finished, pending = cf.wait(pending, timeout=POLL, return_when=cf.FIRST_COMPLETED)
                if not finished:
                    self._check_workers()
                    continue
                self._alone_since = None
                for future in finished:
                    item = futures[future]
                    try:
                        result, error = future.result(), None
                    except cf.BrokenExecutor:
                        raise
                    except Exception as exc:       # one run's error must not lose the others
                        result, error = None, exc
                    bar.update(failed=error is not None or bool(failed and failed(result)))
                    yield item, result, error
        except GeneratorExit:              # the caller stopped iterating: cancel, keep the executor
            raise
        except BaseException:
            if self._terminate is not None:
                self._terminate()
            raise
        finally:
            for future in pending:
                future.cancel()
            bar.close()

    def _check_workers(self) -> None:
        if self._worker_count is None:
            return
        try:
            alive = self._worker_count()
        except Exception:              # the scheduler is unreachable: no worker can be reached either
            alive = 0
        if alive:
            self._alone_since = None
            return
        now = time.monotonic()
        if self._alone_since is None:
            self._alone_since = now
        elif now - self._alone_since > self._worker_timeout:
            raise NoWorkers(f"{self.describe} has had no worker for {self._worker_timeout:g} s; "
                            "start workers (dask worker ADDRESS) and run again to resume")


@contextlib.contextmanager
def make_executor(workers: Optional[int] = None, scheduler: Optional[str] = None, *,
                  packages: Sequence[str] = (), worker_timeout: float = 60.0) -> Iterator[Executor]:
    """An Executor: ``workers`` local processes (default: the CPU count), or the Dask cluster at
    ``scheduler`` with the source of ``packages`` (dotted names, importable here) sent to its
    workers. ``worker_timeout``: how long a cluster may have no worker, at the start or later,
    before NoWorkers."""
    if scheduler:
        from .cluster import dask_executor     # imports distributed: only for a cluster

        with dask_executor(scheduler, packages, worker_timeout) as executor:
            yield executor
        return
    count = max(1, int(workers or multiprocessing.cpu_count()))
    pool = cf.ProcessPoolExecutor(max_workers=count, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=signal.signal, initargs=(signal.SIGINT, signal.SIG_IGN))

    def terminate() -> None:
        # Runs in flight are abandoned (the caller resumes them); waiting for them could take long.
        # Nothing is cancelled here: the pool, seeing its workers gone, fails every pending future
        # itself (cancelling them first races with that in Python 3.11: InvalidStateError).
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=True)

    executor = Executor(pool, f"{count} local processes", terminate=terminate)
    try:
        yield executor
    except BaseException:
        terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_pickled(blob: bytes):
    """The task a cluster runs: ``(fn, args, kwargs)`` travel pickled, so that the scheduler, which
    unpickles task graphs, never needs the code of ``fn``; only the workers import it. An error comes
    back as a value for the same reason: ("raised", pickled error or None, its traceback as text)."""
    fn, args, kwargs = pickle.loads(blob)
    try:
        return ("returned", fn(*args, **kwargs))
    except Exception as error:
        text = "".join(traceback.format_exception(error))
        try:
            payload = pickle.dumps(error)
        except Exception:
            payload = None
        return ("raised", payload, text)


class Progress:
    """A tqdm bar whose postfix counts failed runs (a no-op without a title)."""

    def __init__(self, total: int, title: Optional[str], done_before: int = 0):
        self.failed = 0
        self._bar = None
        if title:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="run", smoothing=0.05, dynamic_ncols=True,
                             desc=f"{title} ({done_before} already done)" if done_before else title)

    def update(self, failed: bool = False) -> None:
        self.failed += bool(failed)
        if self._bar is not None:
            if failed:
                self._bar.set_postfix(failed=self.failed, refresh=False)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
