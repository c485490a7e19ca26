"""The noise-and-selection section of the study's report (examples/overlay_study/noise_report.py) on
synthetic sweeps of known variability: the CVs it reports are the ones put in, a planted effect in
one place is found and flagged as beyond its permutation null, a sweep without effect is not, and
the section needs the whole design. (The statistics themselves: test_overlay_study_inference.py.)
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from examples.overlay_study import noise_report  # noqa: E402
from examples.overlay_study.noise_report import FIGURE, design_values, sweep_facts, write_section  # noqa: E402
from examples.overlay_study.parameters import full_sweep  # noqa: E402

pytestmark = pytest.mark.timeout(240)

PNG = b"\x89PNG\r\n\x1a\n"


def _records(cv=0.2, seed_cv=0.3, planted=None, factor=0.5, rng_seed=0, seeds=5):
    """The whole design, log-normal runs: count around 100 and time around 10 s (the same draw, so
    the two are fully correlated), samples above 30 N all at 50 N; each seed scales its runs by a
    common factor (CV ``seed_cv``); ``planted`` (pattern, place) multiplies its runs by ``factor``."""
    rng = np.random.default_rng(rng_seed)
    sigma, seed_sigma = math.sqrt(math.log1p(cv * cv)), math.sqrt(math.log1p(seed_cv * seed_cv))
    seed_factor = np.exp(rng.standard_normal(seeds) * seed_sigma)
    records = []
    for spec in full_sweep(seeds):
        value = seed_factor[spec.seed] * math.exp(sigma * rng.standard_normal() - sigma ** 2 / 2)
        if planted == (spec.pattern, spec.place):
            value *= factor
        count = max(1, int(round(100 * value)))
        records.append({"key": spec.key, "setup": "x", "spec": spec.as_dict(),
                        "metrics": {"failed": None, "jammed": False, "done": True, "time_s": 10.0 * value,
                                    "above": count, "sum_above": 50.0 * count, "sumsq_above": 2500.0 * count}})
    return records


def test_the_reported_variability_is_the_one_put_in():
    facts = sweep_facts(design_values(_records(cv=0.2)), sweeps=200)
    time = facts["metrics"]["time"]
    # Within a seed the seed's factor cancels; 5 × 271 runs estimate a CV of 20 % to ≈ ±1 %.
    assert time["run_cv"] == pytest.approx(0.2, abs=0.015)
    # Over the seeds the seed's factor (CV 30 %) adds: √((1 + 0.2²)(1 + 0.3²) − 1) = 36.6 %; 40
    # seeds draw that factor's spread to ≈ ±4 %.
    many = sweep_facts(design_values(_records(cv=0.2, seeds=40)), sweeps=50)["metrics"]["time"]
    assert many["unpaired_cv"] == pytest.approx(math.sqrt(1.04 * 1.09 - 1), abs=0.06)
    assert many["run_cv"] == pytest.approx(0.2, abs=0.01)
    assert time["effective_cv"] == pytest.approx(0.2, abs=0.03)          # 270 means of 5 runs
    # The log ratio of two independent runs: √2 · σ_log.
    assert time["paired_cv"] == pytest.approx(math.sqrt(2 * math.log1p(0.04)), abs=0.02)
    assert facts["metrics"]["mean"]["run_cv"] == pytest.approx(0.0, abs=1e-12)   # every sample at 50 N
    assert facts["correlation"][0][1] == pytest.approx(1.0, abs=0.01)


def test_a_planted_effect_stands_out_of_its_null_and_no_effect_does_not():
    planted = sweep_facts(design_values(_records(planted=("lissajous", "XZ"))), sweeps=400)["metrics"]["time"]
    assert planted["top"][0][0] == "lissajous XZ"
    assert planted["top"][0][1] == pytest.approx(-50.0, abs=15.0)
    assert planted["p_best_place"] < 0.01
    # Halving a place's 30 parameterisations (CV 20 %, 5 runs): the FDR-held tests find some of
    # them, and nothing else.
    for design in ("paired", "unpaired"):
        found = planted[f"{design}_discoveries"]
        assert found and all(name.startswith("lissajous-XZ-") for name in found)
    nothing = [sweep_facts(design_values(_records(rng_seed=s)), sweeps=200)["metrics"]["time"] for s in range(1, 4)]
    assert min(f["p_best_place"] for f in nothing) > 0.01
    assert not any(f["paired_discoveries"] or f["unpaired_discoveries"] for f in nothing)


def test_the_section_needs_the_whole_design(tmp_path):
    records = _records()
    assert design_values(records[:-1]) is None
    records[7]["metrics"]["failed"] = "target refused"
    assert design_values(records) is None
    assert "Needs the whole design" in write_section(records, tmp_path, "t")
    assert not (tmp_path / FIGURE).exists()


def test_the_section_writes_its_tables_numbers_and_figure(tmp_path, monkeypatch):
    # Fewer rows and curve points than the report's, to keep the test short; same code paths.
    monkeypatch.setattr(noise_report, "POWER_ROWS", (("paired", 0.05), ("unpaired", 0.1), ("unpaired", 0.2),
                                                     ("unpaired", 0.4)))
    monkeypatch.setattr(noise_report, "CURVE_RUNS", (2, 5, 20, 100))
    text = write_section(_records(), tmp_path, "synthetic", sweeps=200, power_sweeps=40)
    for heading in ("### What this sweep's own runs say", "### The thesis' design when overlays do nothing",
                    "### Runs needed to find a real effect"):
        assert heading in text
    assert (tmp_path / FIGURE).read_bytes()[:8] == PNG
    numbers = json.loads((tmp_path / "noise.json").read_text())
    assert {"sweep", "thesis_null", "power"} <= numbers.keys()
    assert len(numbers["thesis_null"]["grid"]) == 16
    # More variable runs need more runs: the table's unpaired rows grow with the CV.
    unpaired = [row["runs"]["0.1/1"] for row in numbers["power"]["rows"] if row["design"] == "unpaired" and not row["note"]]
    assert unpaired == sorted(unpaired) and len(set(unpaired)) == len(unpaired)
