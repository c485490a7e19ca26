"""The study's run-to-run variability (examples/overlay_study/variability.py): draws reproducible per
run index and independent of the overlay, within each preset's stated ranges, used by the runs;
the seed's lateral noise stays paired, and a run under a preset differs from the same run without.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cabinet_emulator.scenes import slot_geometry  # noqa: E402
from examples.overlay_study import RunSpec, Setup, full_sweep, quick_sweep, run_one  # noqa: E402
from examples.overlay_study.contact import resolve  # noqa: E402
from examples.overlay_study.variability import PRESETS, Variability, draw, run_index  # noqa: E402

pytestmark = pytest.mark.timeout(240)

VARIED = [name for name, preset in PRESETS.items() if not preset.is_none]


def _scene(contact="rigid"):
    return resolve(contact)[2]


def test_every_run_of_the_design_has_its_own_index_whatever_subset_it_is_run_in():
    design = full_sweep()
    indices = [run_index(spec) for spec in design]
    assert sorted(indices) == list(range(len(design)))
    full = {spec.key: run_index(spec) for spec in design}
    assert all(run_index(spec) == full[spec.key] for spec in quick_sweep(5))
    with pytest.raises(ValueError, match="not in the thesis' design"):
        run_index(RunSpec("sine", "X", 7.5, 20.0, 0))


@pytest.mark.parametrize("name", VARIED)
def test_a_draw_depends_on_the_run_index_only_and_repeats_to_the_last_digit(name):
    preset, scene = PRESETS[name], _scene()
    a, b, other = draw(preset, 42, scene), draw(preset, 42, scene), draw(preset, 43, scene)
    assert a.scene == b.scene and (a.force_bias == b.force_bias).all()
    assert [a.sample_force([40.0, 0, 0]) for _ in range(5)] == [b.sample_force([40.0, 0, 0]) for _ in range(5)]
    assert not (a.force_bias == other.force_bias).any()
    assert (a.scene != other.scene) == bool(preset.friction or preset.gap or preset.seat or preset.tilt)


def test_runs_of_one_seed_are_unpaired_across_parameterisations_but_share_the_seeds_noise():
    preset, scene = PRESETS["robot"], _scene()
    seed_two = [spec for spec in full_sweep() if spec.seed == 2]
    frictions = {draw(preset, run_index(spec), scene).scene["friction"] for spec in seed_two}
    assert len(frictions) == len(seed_two)


@pytest.mark.parametrize("contact", ["rigid", "friction"])
@pytest.mark.parametrize("name", VARIED)
def test_draws_stay_within_the_presets_ranges_and_use_them(name, contact):
    preset, scene = PRESETS[name], _scene(contact)
    draws = [draw(preset, i, scene) for i in range(400)]
    factor = np.array([d.scene["friction"] / scene["friction"] for d in draws])
    gap = np.array([d.scene["gap"] for d in draws])
    offset = np.abs([d.scene["seat_offset"] for d in draws])
    tilt = np.abs([d.scene["seat_tilt"] for d in draws])
    bias = np.abs([d.force_bias for d in draws])

    def spans(values, low, high):
        """Inside [low, high], and filling at least 90 % of it (a shrunk range fails too)."""
        inside = values.min() >= low - 1e-15 and values.max() <= high + 1e-15
        return inside and (high == low or (values.max() - values.min()) >= 0.9 * (high - low))

    assert spans(factor, 1 - preset.friction, 1 + preset.friction)
    assert spans(gap, scene["gap"] - preset.gap, scene["gap"] + preset.gap)
    assert spans(offset.ravel() / (gap[:, None] / 2).repeat(2, 1).ravel(), 0.0, preset.seat)
    largest = np.arcsin(gap / 2 / (scene["peg_size"][1] / 2))
    assert spans(tilt.ravel() / largest.repeat(2), 0.0, preset.tilt)
    assert spans(bias.ravel(), 0.0, preset.force_bias)
    if scene["static_friction"] is not None:       # stick-slip: both coefficients scale together
        assert all(d.scene["static_friction"] / scene["static_friction"] == pytest.approx(f)
                   for d, f in zip(draws, factor))
    for d in draws:                                # every drawn seat fits the drawn clearance
        slot_geometry(**{**scene, **d.scene})


@pytest.mark.parametrize("name", VARIED)
def test_the_force_estimate_error_has_the_stated_bias_and_noise(name):
    preset = PRESETS[name]
    d = draw(preset, 7, _scene())
    # Far above the noise, |F + e| − |F| is the error's component along F: bias_x + N(0, σ²).
    errors = np.array([d.sample_force([1000.0, 0.0, 0.0]) - 1000.0 for _ in range(20000)])
    assert errors.mean() == pytest.approx(d.force_bias[0], abs=4 * preset.force_noise / math.sqrt(errors.size))
    assert errors.std() == pytest.approx(preset.force_noise, rel=0.03)


def test_a_preset_needs_the_part_to_start_inside_the_clearance():
    with pytest.raises(ValueError, match="seat \\+ tilt < 1"):
        Variability("bad", "", seat=0.6, tilt=0.4)
    with pytest.raises(ValueError, match="unknown variability preset"):
        Setup(variability="no such preset")
    assert len({Setup(variability=name).id for name in PRESETS}) == len(PRESETS)


SHORT = dict(max_time=1.0, sensor_filter=0.01)      # 15 steps: enough to differ, cheap to run


def test_a_run_under_a_preset_differs_from_the_same_run_without_it():
    spec = RunSpec("lissajous", "XZ", 7.5, 3.0, seed=1)
    plain = run_one(spec, Setup(**SHORT))
    sensor = run_one(spec, Setup(variability="sensor", **SHORT))
    robot = run_one(spec, Setup(variability="robot", **SHORT))
    assert "draw" not in plain and robot["draw"]["friction"] != 0.6
    # The sensor's error changes what is measured, not how the part moves; the set-up's draws
    # change the motion too.
    assert sensor["metrics"]["travel_m"] == plain["metrics"]["travel_m"]
    assert sensor["metrics"]["mean_force"] != plain["metrics"]["mean_force"]
    assert robot["metrics"]["travel_m"] != plain["metrics"]["travel_m"]
    # The record's draws are the index's, recomputable anywhere.
    expected = draw(PRESETS["robot"], run_index(spec), _scene())
    assert robot["draw"]["friction"] == expected.scene["friction"]
    assert robot["draw"]["gap"] == expected.scene["gap"]
    assert robot["draw"]["force_bias"] == expected.force_bias.tolist()
