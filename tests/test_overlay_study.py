"""The overlay-study runner end to end: the --quick sweep through the real CLI on local processes
and on a Dask cluster started as the docs say (``dask scheduler``, ``dask worker``, from the
repository root, nothing of the checkout on their path), the outputs it writes, their agreement to
the last digit (with and without run-to-run variability), resume, and Ctrl-C.

The physics of the runs is not under test here (tests/test_contact_scenes.py and the study's
write-up cover it); what is: a run's numbers depend only on its parameters and seed, whichever
executor ran it, and an interrupted sweep picks up exactly where it stopped.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from examples.overlay_study.parameters import confirmation, full_sweep, quick_sweep, rng_for  # noqa: E402
from examples.overlay_study.sweep import load_records  # noqa: E402
from dask_processes import bare_environment  # noqa: E402

pytestmark = pytest.mark.timeout(240)

FIGURES = ("mean_force_above_threshold.png", "count_above_threshold.png", "execution_time.png")
PNG = b"\x89PNG\r\n\x1a\n"


def _command(*args: str):
    # As the docs say: ``python -m examples.overlay_study`` from the repository root.
    return [sys.executable, "-m", "examples.overlay_study", "--quick", *args]


def _cli(*args: str) -> subprocess.CompletedProcess:
    result = subprocess.run(_command("--no-progress", *args), cwd=ROOT, env=bare_environment(),
                            capture_output=True, text=True, timeout=200)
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
        assert m["done"] and 2.0 < m["time_s"] < 20.0    # --quick runs finish: no censored times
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


def test_a_dask_cluster_started_as_documented_gives_the_same_numbers_to_the_last_digit(local_run, tmp_path,
                                                                                      bare_dask_cluster):
    out, _ = local_run
    _cli("--scheduler", bare_dask_cluster.address, "--out", str(tmp_path))
    dask_out = tmp_path / "rigid" / "quick"
    for name in FIGURES + ("summary.md",):
        assert (dask_out / name).exists()
    _assert_same_numbers(load_records(dask_out / "runs.jsonl"), load_records(out / "runs.jsonl"))
    assert (dask_out / "summary.md").read_text() == (out / "summary.md").read_text()


def test_variability_draws_are_the_same_on_local_processes_and_on_dask(tmp_path, bare_dask_cluster):
    _cli("--variability", "robot", "--workers", "2", "--out", str(tmp_path / "local"))
    _cli("--variability", "robot", "--scheduler", bare_dask_cluster.address, "--out", str(tmp_path / "dask"))
    local, dask = (load_records(tmp_path / where / "rigid+robot" / "quick" / "runs.jsonl") for where in ("local", "dask"))
    _assert_same_numbers(local, dask)
    assert all(a["draw"] == b["draw"] for a, b in zip(sorted(local, key=lambda r: r["key"]),
                                                       sorted(dask, key=lambda r: r["key"])))


def test_ctrl_c_ends_the_sweep_with_one_line_and_keeps_whole_records(tmp_path):
    out = tmp_path / "rigid" / "quick" / "runs.jsonl"
    # As from a terminal: SIGINT at its default (a suite run in the background inherits it ignored,
    # and Python then installs no KeyboardInterrupt).
    process = subprocess.Popen(_command("--seeds", "3", "--workers", "2", "--out", str(tmp_path)), cwd=ROOT,
                               env=bare_environment(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        while not (out.exists() and out.read_text().count("\n") >= 1):   # a sweep well under way
            assert process.poll() is None, process.communicate()
            time.sleep(0.05)
        os.killpg(process.pid, signal.SIGINT)     # what Ctrl-C in a terminal does: the whole group
        stdout, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, stdout + stderr
    assert "Traceback" not in stdout + stderr
    # Besides the progress bar's lines, one line says what happened.
    message = [line for line in stderr.replace("\r", "\n").splitlines() if line.strip()
               and not line.startswith("overlay study")]
    assert len(message) == 1 and message[0].startswith("interrupted: ") and "run the same command again" in message[0]
    saved = load_records(out)
    assert f"{len(saved)} runs saved" in message[0] and 1 <= len(saved) < 15
    assert out.read_text().endswith("\n")         # no torn line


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


def test_confirm_runs_a_parameterisation_and_the_baseline_on_seeds_the_sweep_never_used(tmp_path):
    specs = confirmation("lissajous-XZ-7.5Hz-3N", runs=3)
    assert sorted((s.parameterisation, s.seed) for s in specs) == sorted(
        [("baseline", k) for k in (5, 6, 7)] + [("lissajous-XZ-7.5Hz-3N", k) for k in (5, 6, 7)])
    assert not {s.key for s in specs} & {s.key for s in full_sweep()}
    result = _cli("--confirm", "lissajous-XZ-7.5Hz-3N", "--confirm-runs", "2", "--workers", "2", "--out", str(tmp_path))
    text = (tmp_path / "rigid" / "confirm-lissajous-XZ-7.5Hz-3N" / "confirm.md").read_text()
    assert "2 seeds with both runs" in text and "seeds 5–6" in text and "| count > 30 N |" in text
    assert text.strip() in result.stdout
    refused = subprocess.run(_command("--confirm", "lissajous-XZ-7Hz-3N"), cwd=ROOT, env=bare_environment(),
                             capture_output=True, text=True, timeout=200)
    assert refused.returncode == 2 and "unknown parameterisation" in refused.stderr
