"""cabinet_emulator.executor on local processes and on a Dask cluster started as the docs say
(separate ``dask scheduler`` and ``dask worker`` processes that cannot import anything of the
checkout): code named by the caller is sent to the workers, errors come back as errors and count
as failures, a cluster without workers is an error within the stated timeout, not a hang.

The work is a toy package written to a temporary directory, importable only by this process: a
worker can only run it if its source was sent.
"""

from __future__ import annotations

import concurrent.futures as cf
import importlib
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cabinet_emulator.executor import NoWorkers, make_executor
from dask_processes import dask_cluster, kill

pytestmark = pytest.mark.timeout(240)

TOY = '''
import os, time
from pathlib import Path

VERSION = {version}


def square(x):
    if x % 2:
        raise ValueError(f"odd item {{x}}")
    return x * x + VERSION


def where(_):
    return __file__


def block(marker):
    """Say that the task started, then outlast any test."""
    Path(marker).write_text(str(os.getpid()))
    time.sleep(600)
'''


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """write(version) (re)writes the package ``toyjobs`` under tmp_path/src; returns its module."""
    source = tmp_path / "src"
    (source / "toyjobs").mkdir(parents=True)
    monkeypatch.syspath_prepend(str(source))

    def write(version: int = 0):
        (source / "toyjobs" / "__init__.py").write_text(TOY.format(version=version))
        importlib.invalidate_caches()
        sys.modules.pop("toyjobs", None)
        return importlib.import_module("toyjobs")

    yield write
    sys.modules.pop("toyjobs", None)


def _outcomes(executor, fn, items, **options):
    return {item: (result, error) for item, result, error in executor.map_unordered(fn, items, **options)}


def test_local_processes_run_every_item_and_count_errors_and_failed_results_as_failures(toy, capsys):
    toyjobs = toy()
    with make_executor(workers=2) as executor:
        outcomes = _outcomes(executor, toyjobs.square, range(6), progress="toy", failed=lambda r: r == 16)
    assert {k: r for k, (r, e) in outcomes.items() if e is None} == {0: 0, 2: 4, 4: 16}
    for odd in (1, 3, 5):
        assert isinstance(outcomes[odd][1], ValueError) and str(outcomes[odd][1]) == f"odd item {odd}"
    bar = capsys.readouterr().err
    assert "6/6" in bar and "failed=4" in bar       # 3 raised + the result the caller calls failed


def test_a_bare_cluster_runs_the_callers_code_sent_to_it(toy, bare_dask_cluster):
    toyjobs = toy()
    with make_executor(scheduler=bare_dask_cluster.address, packages=["toyjobs"]) as executor:
        outcomes = _outcomes(executor, toyjobs.square, range(4))
        places = _outcomes(executor, toyjobs.where, range(4))
    assert outcomes[0] == (0, None) and outcomes[2] == (4, None)
    assert isinstance(outcomes[1][1], ValueError) and str(outcomes[1][1]) == "odd item 1"
    local = Path(toyjobs.__file__).resolve()
    for path, error in places.values():
        assert error is None and Path(path).resolve() != local and "sources-" in path


def test_the_workers_run_the_callers_current_version_not_a_copy_from_before(toy, bare_dask_cluster):
    for version in (10, 20):
        toyjobs = toy(version)
        with make_executor(scheduler=bare_dask_cluster.address, packages=["toyjobs"]) as executor:
            outcomes = _outcomes(executor, toyjobs.square, [2, 4])
        assert outcomes == {2: (4 + version, None), 4: (16 + version, None)}


def test_a_package_that_is_not_importable_here_is_refused_before_anything_runs(bare_dask_cluster):
    with pytest.raises(ModuleNotFoundError, match="no_such_package"):
        with make_executor(scheduler=bare_dask_cluster.address, packages=["no_such_package"]):
            pass


def test_a_cluster_without_workers_is_an_error_not_a_wait(tmp_path):
    with dask_cluster(tmp_path / "logs") as cluster:
        with pytest.raises(NoWorkers, match="no Dask worker joined"):
            with make_executor(scheduler=cluster.address, worker_timeout=2.0):
                pass


def test_a_cluster_whose_last_worker_dies_is_an_error_not_a_wait(toy, tmp_path):
    toyjobs = toy()
    marker = tmp_path / "started"
    with dask_cluster(tmp_path / "logs", workers=1) as cluster:
        worker = cluster.processes[-1]

        def kill_when_busy():
            while not marker.exists():
                time.sleep(0.05)
            kill(worker)

        killer = threading.Thread(target=kill_when_busy, daemon=True)
        killer.start()
        with make_executor(scheduler=cluster.address, packages=["toyjobs"], worker_timeout=3.0) as executor:
            with pytest.raises(NoWorkers, match="has had no worker for 3 s"):
                list(executor.map_unordered(toyjobs.block, [str(marker)]))
        killer.join(timeout=60)
        assert worker.poll() is not None


def test_a_scheduler_nobody_listens_at_is_a_connection_error():
    with pytest.raises(ConnectionError, match="cannot reach the Dask scheduler"):
        with make_executor(scheduler="tcp://127.0.0.1:9", worker_timeout=2.0):
            pass


def test_a_local_executor_gives_concurrent_futures(toy):
    toyjobs = toy(1)
    with make_executor(workers=1) as executor:
        future = executor.submit(toyjobs.square, 4)
        assert isinstance(future, cf.Future) and future.result(timeout=120) == 17


def test_the_executor_imports_dask_only_for_a_cluster():
    # An installed package (the learning environments' evaluation) uses the executor without the
    # "dask" extra: neither the module nor a local batch may import it.
    code = ("import sys; from cabinet_emulator.executor import make_executor\n"
            "with make_executor(workers=1) as executor: assert executor.submit(abs, -3).result() == 3\n"
            "assert not {'dask', 'distributed'} & set(sys.modules), sorted(m for m in sys.modules if 'dask' in m)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
