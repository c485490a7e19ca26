"""The overlay study's metrics on synthetic data with known answers: the 30 N threshold, the
execution time interpolated at the 30 cm crossing, the aggregation over seeds and the reductions
against the baseline, censored (jammed) values marked; and, through real runs, the seed pairing
(seed k commands the same lateral noise in every parameterisation) and the thesis' two readings
of its controller settings as the runs send them.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from examples.overlay_study import RunSpec, Setup, run_one  # noqa: E402
from examples.overlay_study.__main__ import READINGS  # noqa: E402
from examples.overlay_study.report import BASELINE_KEY, aggregate, best, summary_markdown  # noqa: E402
from examples.overlay_study.run import _metrics  # noqa: E402
from libiiwa.client import LibIiwa  # noqa: E402

pytestmark = pytest.mark.timeout(240)

SETUP = Setup()          # 30 N, 30 cm, 15 Hz


def test_only_samples_strictly_above_30_n_count_and_their_statistics_are_theirs():
    forces = [10.0, 29.999, 30.0, 30.001, 45.0, 60.0]
    m = _metrics(forces, [0.01 * k for k in range(1, 7)], 0.4, SETUP, None)
    above = np.array([30.001, 45.0, 60.0])
    assert m["samples"] == 6 and m["above"] == 3
    assert m["mean_above"] == pytest.approx(above.mean()) and m["std_above"] == pytest.approx(above.std())
    assert m["sum_above"] == pytest.approx(above.sum()) and m["sumsq_above"] == pytest.approx((above ** 2).sum())
    assert m["max_force"] == 60.0
    quiet = _metrics([5.0, 30.0], [0.01, 0.02], 0.2, SETUP, None)
    assert quiet["above"] == 0 and quiet["mean_above"] is None and quiet["sum_above"] == 0.0


@pytest.mark.parametrize("travel, expected_steps", [
    ([0.10, 0.20, 0.28, 0.32], 3.5),      # the crossing halfway through the 4th step
    ([0.10, 0.20, 0.29, 0.30], 4.0),      # exactly at the 4th sample
    ([0.31], 0.3 / 0.31),                 # in the first step: from the start (0 m at t = 0)
    ([0.05, 0.10, 0.15, 0.20, 0.25, 0.29, 0.33], 6.25),
])
def test_the_execution_time_is_interpolated_at_the_30_cm_crossing(travel, expected_steps):
    m = _metrics([1.0] * len(travel), travel, len(travel) / 15.0, SETUP, None)
    assert m["done"] and not m["jammed"] and m["failed"] is None
    assert m["time_s"] == pytest.approx(expected_steps / 15.0, rel=1e-12)


def test_a_run_short_of_30_cm_is_jammed_at_the_bound_and_a_failed_one_is_neither():
    jammed = _metrics([40.0] * 300, list(np.linspace(0.001, 0.2, 300)), 20.0, SETUP, None)
    assert not jammed["done"] and jammed["jammed"] and jammed["time_s"] == 20.0
    failed = _metrics([40.0] * 10, [0.01 * k for k in range(1, 11)], 0.667, SETUP, "motion failed: X")
    assert not failed["done"] and not failed["jammed"] and failed["failed"] == "motion failed: X"
    # A failed run that had passed 30 cm is still not "done": its last command was refused.
    assert not _metrics([1.0, 1.0], [0.2, 0.31], 0.13, SETUP, "target refused")["done"]


def _record(spec: RunSpec, above: list, time_s: float, jammed=False, failed=None) -> dict:
    forces = np.array(above, dtype=float)
    return {"key": spec.key, "spec": spec.as_dict(), "setup": "x",
            "metrics": {"failed": failed, "jammed": jammed, "done": not jammed and not failed, "time_s": time_s,
                        "above": int(forces.size), "sum_above": float(forces.sum()),
                        "sumsq_above": float((forces ** 2).sum())}}


BASE = [RunSpec("none", "", 0.0, 0.0, s) for s in range(3)]


def _sweep(scale_count=0.5, scale_time=0.8, jammed_seed=None):
    """Three seeds; Lissajous XZ 7.5 Hz 3 N has, seed by seed, half the samples above 30 N (each
    4 N lower) and 80 % of the time; sine X 10 Hz 1 N is the baseline again."""
    records = []
    for seed, (n, t) in enumerate([(40, 10.0), (60, 12.0), (20, 8.0)]):
        records.append(_record(BASE[seed], [50.0] * n, t))
        records.append(_record(RunSpec("lissajous", "XZ", 7.5, 3.0, seed), [46.0] * int(n * scale_count),
                               t * scale_time, jammed=seed == jammed_seed))
        records.append(_record(RunSpec("sine", "X", 10.0, 1.0, seed), [50.0] * n, t))
    return records


def test_aggregation_over_seeds_and_reductions_against_the_same_seeds_baseline():
    cells = aggregate(_sweep())
    base = cells[BASELINE_KEY]
    assert base.value("count") == 40.0 and base.value("time") == 10.0 and base.value("mean") == 50.0
    assert base.spread("count") == pytest.approx(20.0) and base.spread("time") == pytest.approx(2.0)
    lissajous = cells[("lissajous", "XZ", 7.5, 3.0)]
    assert lissajous.value("count") == 20.0 and lissajous.value("time") == pytest.approx(8.0)
    assert lissajous.value("mean") == 46.0 and lissajous.spread("mean") == pytest.approx(0.0, abs=1e-9)
    for metric, expected in (("count", -50.0), ("time", -20.0), ("mean", -8.0)):
        change, frequency, amplitude, _ = best(cells, "lissajous", "XZ", metric, base)
        assert (change, frequency, amplitude) == (pytest.approx(expected), 7.5, 3.0)
        assert best(cells, "sine", "X", metric, base)[0] == pytest.approx(0.0, abs=1e-12)
    assert best(cells, "spiral", "XZ", "count", base) is None


def test_the_pooled_mean_force_weights_every_sample_not_every_run():
    cells = aggregate([_record(RunSpec("spiral", "XY", 5.0, 2.0, 0), [40.0] * 3, 9.0),
                       _record(RunSpec("spiral", "XY", 5.0, 2.0, 1), [80.0], 9.0)])
    cell = cells[("spiral", "XY", 5.0, 2.0)]
    assert cell.value("mean") == pytest.approx(50.0)                 # (3·40 + 80) / 4, not (40 + 80) / 2
    assert cell.spread("mean") == pytest.approx(math.sqrt((3 * 10 ** 2 + 30 ** 2) / 4))


def test_failed_runs_are_left_out_and_counted_and_jammed_ones_are_marked_as_censored():
    records = _sweep(jammed_seed=1)
    records.append(_record(RunSpec("lissajous", "XZ", 7.5, 3.0, 3), [50.0] * 99, 1.0, failed="target refused"))
    cells = aggregate(records)
    cell = cells[("lissajous", "XZ", 7.5, 3.0)]
    assert (cell.runs, cell.failed, cell.jammed) == (3, 1, 1)
    assert cell.value("count") == 20.0                               # the failed run's 99 samples are not in it
    text = summary_markdown(cells, "rigid", "x", 30.0, 20.0)
    assert "10 runs, 1 jammed" in text and "1 failed (excluded)" in text
    row = next(line for line in text.splitlines() if line.startswith("| lissajous | XZ |"))
    assert row.count("†1") == 3 and "-50.0 % (7.5 Hz, 3 N) †1" in row
    assert "lower bounds (censored values)" in text
    clean = summary_markdown(aggregate(_sweep()), "rigid", "x", 30.0, 20.0)
    assert "†" not in clean and "censored" not in clean


def _commanded_offsets(monkeypatch, spec, setup):
    """Run ``spec`` and return the offsets it commanded from the TCP position it had just read."""
    offsets, last = [], {}
    state, command = LibIiwa.state, LibIiwa.command_cartesian_pose

    def reading(self, *args, **kwargs):
        value = state(self, *args, **kwargs)
        last["tcp"] = np.array(value.tcp_position)
        return value

    def commanding(self, position, *args, **kwargs):
        offsets.append(np.asarray(position) - last["tcp"])
        return command(self, position, *args, **kwargs)

    monkeypatch.setattr(LibIiwa, "state", reading)
    monkeypatch.setattr(LibIiwa, "command_cartesian_pose", commanding)
    run_one(spec, setup)
    monkeypatch.undo()
    return np.array(offsets)


def test_seed_k_commands_the_same_lateral_noise_in_every_parameterisation(monkeypatch):
    short = Setup(max_time=0.4)                      # 6 steps
    baseline = _commanded_offsets(monkeypatch, RunSpec("none", "", 0.0, 0.0, 2), short)
    overlay = _commanded_offsets(monkeypatch, RunSpec("spiral", "YZ", 12.5, 5.0, 2), short)
    varied = _commanded_offsets(monkeypatch, RunSpec("sine", "Z", 2.5, 1.0, 2), Setup(max_time=0.4, variability="robot"))
    other_seed = _commanded_offsets(monkeypatch, RunSpec("none", "", 0.0, 0.0, 3), short)
    assert baseline.shape == (6, 3)
    # (target − TCP) recovers the offset to the rounding of adding it to a ≈ 0.5 m position.
    assert np.allclose(baseline, overlay, rtol=0, atol=1e-15) and np.allclose(baseline, varied, rtol=0, atol=1e-15)
    assert not np.isclose(baseline[:, [0, 2]], other_seed[:, [0, 2]]).any()
    assert np.allclose(baseline[:, 1], 0.01, atol=1e-12)             # +1 cm along Y each step
    assert (np.abs(baseline[:, [0, 2]]) <= 0.01).all()               # U(−1, 1) cm on X and Z


@pytest.mark.parametrize("reading, rotational, translational_damping", [
    ("viscous", 200.0, None), ("rotational", 250.0, (0.7, 0.7, 0.7))])
def test_both_readings_of_the_thesis_controller_are_what_the_runs_send(monkeypatch, reading, rotational,
                                                                      translational_damping):
    sent = {}
    stiffness, damping = LibIiwa.set_cartesian_stiffness, LibIiwa.set_cartesian_damping
    monkeypatch.setattr(LibIiwa, "set_cartesian_stiffness",
                        lambda self, t, r=None, *a, **k: sent.update(stiffness=(t, r)) or stiffness(self, t, r, *a, **k))
    monkeypatch.setattr(LibIiwa, "set_cartesian_damping",
                        lambda self, t, r=None, *a, **k: sent.update(damping=(t, r)) or damping(self, t, r, *a, **k))
    setup = Setup(max_time=0.2, **READINGS[reading])
    run_one(RunSpec("none", "", 0.0, 0.0, 0), setup)
    assert sent["stiffness"] == ((3500.0,) * 3, (rotational,) * 3)
    assert sent["damping"][1] == (0.7,) * 3
    if translational_damping is None:
        # 250 N·s/m as Lehr ratios at the start pose (examples/overlay_study.md): 0.604 / 0.842 / 0.780.
        assert sent["damping"][0] == (0.604, 0.842, 0.78)
    else:
        assert sent["damping"][0] == translational_damping
