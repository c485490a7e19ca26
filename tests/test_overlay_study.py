"""The overlay-study runner end to end: the --quick sweep through the real CLI on local processes
and on a Dask cluster, the outputs it writes, their agreement to the last digit, and resume.

The physics of the runs is not under test here (tests/test_contact_scenes.py and the study's
write-up cover it); what is: a run's numbers depend only on its parameters and seed, whichever
executor ran it, and an interrupted sweep picks up exactly where it stopped.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from examples.overlay_study.parameters import full_sweep, quick_sweep, rng_for  # noqa: E402
from examples.overlay_study.sweep import load_records  # noqa: E402

pytestmark = pytest.mark.timeout(240)

FIGURES = ("mean_force_above_threshold.png", "count_above_threshold.png", "execution_time.png")
PNG = b"\x89PNG\r\n\x1a\n"


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    result = subprocess.run([sys.executable, "-m", "examples.overlay_study", "--quick", "--no-progress", *args],
                            cwd=ROOT, env=env, capture_output=True, text=True, timeout=200)
    assert result.returncode == 0, result.stdout + result.stderr
    return result


def _by_key(records):
    return {r["key"]: r for r in records}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    result = _cli("--workers", "2", "--out", str(out))
    return out / "rigid" / "quick", result


def test_the_sweep_has_the_thesis_size_and_shared_seeds():
    runs = full_sweep()
    assert len(runs) == 1355 and len({r.key for r in runs}) == 1355
    assert sum(r.is_baseline for r in runs) == 5
    assert {r.seed for r in runs} == set(range(5))
    # Seed k draws the same noise whatever the parameterisation: comparisons are paired.
    assert (rng_for(3).uniform(size=4) == rng_for(3).uniform(size=4)).all()
    assert not (rng_for(3).uniform(size=4) == rng_for(4).uniform(size=4)).any()


def test_quick_writes_records_figures_and_summary(local_run):
    out, result = local_run
    records = load_records(out / "runs.jsonl")
    assert sorted(r["key"] for r in records) == sorted(s.key for s in quick_sweep())
    assert len({r["setup"] for r in records}) == 1
    for r in records:
        m = r["metrics"]
        assert m["samples"] == m["steps"] > 0 and 0 <= m["above"] <= m["samples"]
        assert m["done"] + m["jammed"] + bool(m["failed"]) == 1
        assert 0 < m["time_s"] <= 10.0 + 1e-9
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == PNG
    summary = (out / "summary.md").read_text()
    assert "| overlay | place |" in summary and "lissajous | XZ" in summary and "-55 %" in summary
    assert summary.strip() in result.stdout
    assert json.loads((out / "setup.json").read_text())["id"] == records[0]["setup"]


def test_a_second_run_adds_nothing(local_run):
    out, _ = local_run
    before = (out / "runs.jsonl").read_bytes()
    result = _cli("--workers", "2", "--out", str(out.parents[1]))
    assert result.stdout.startswith(f"0 runs done, {len(quick_sweep())} already in")
    assert (out / "runs.jsonl").read_bytes() == before


def test_an_interrupted_sweep_resumes_with_the_missing_runs_only(local_run, tmp_path):
    out, _ = local_run
    lines = (out / "runs.jsonl").read_text().splitlines(keepends=True)
    target = tmp_path / "rigid" / "quick"
    target.mkdir(parents=True)
    # The last run is lost and the one before it was being written when the sweep died.
    (target / "runs.jsonl").write_text("".join(lines[:-2]) + lines[-2][: len(lines[-2]) // 2])
    result = _cli("--workers", "1", "--out", str(tmp_path))
    assert result.stdout.startswith(f"2 runs done, {len(lines) - 2} already in")
    assert _by_key(load_records(target / "runs.jsonl")).keys() == _by_key(load_records(out / "runs.jsonl")).keys()
    _assert_same_numbers(load_records(target / "runs.jsonl"), load_records(out / "runs.jsonl"))


def test_a_dask_cluster_gives_the_same_numbers_to_the_last_digit(local_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _ = local_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  env={"PYTHONPATH": str(ROOT)}) as cluster:
        _cli("--scheduler", cluster.scheduler_address, "--out", str(tmp_path))
    dask_out = tmp_path / "rigid" / "quick"
    for name in FIGURES + ("summary.md",):
        assert (dask_out / name).exists()
    _assert_same_numbers(load_records(dask_out / "runs.jsonl"), load_records(out / "runs.jsonl"))
    assert (dask_out / "summary.md").read_text() == (out / "summary.md").read_text()


def _assert_same_numbers(these, those):
    a, b = _by_key(these), _by_key(those)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key]["setup"] == b[key]["setup"]
        assert a[key]["metrics"] == b[key]["metrics"], key     # floats compared exactly


def test_a_contact_model_the_emulator_lacks_is_refused_not_run_as_rigid(tmp_path, capsys, monkeypatch):
    from examples.overlay_study import contact
    from examples.overlay_study.__main__ import main

    monkeypatch.setitem(contact.CONTACT_MODELS, "rigid", contact.ContactModel("rigid", "test", {"no_such_option": 1.0}))
    with pytest.raises(contact.UnsupportedContactModel, match="no_such_option"):
        contact.resolve("rigid")
    assert main(["--quick", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "does not implement" in capsys.readouterr().err
    assert not list(tmp_path.rglob("runs.jsonl"))
