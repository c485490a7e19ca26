"""The instruction-count benchmark's scenarios simulate what they say (the counting itself needs
valgrind and minutes, so it is run by hand: python benchmarks/instructions.py)."""

import importlib.util
import os
import sys

import pytest

_BENCHMARKS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")
sys.path.insert(0, _BENCHMARKS)   # as when the script runs: its folder first (for scenarios.py)
_spec = importlib.util.spec_from_file_location("benchmark_instructions", os.path.join(_BENCHMARKS, "instructions.py"))
instructions = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(instructions)


@pytest.mark.parametrize("name", instructions.SCENARIOS)
def test_each_scenario_simulates_the_seconds_asked_for(name):
    # The count is the difference of a 1 s and a 2 s run over 1000 ticks: both must simulate
    # whole seconds (to within the 15 Hz step of the servo scenarios).
    for seconds in (1, 2):
        assert instructions.scenario(name, seconds) == pytest.approx(seconds, abs=1 / 15 + 1e-9)


def test_an_unknown_scenario_is_refused():
    with pytest.raises(ValueError, match="unknown scenario"):
        instructions.scenario("teleport", 1)
