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


def _run_module():
    spec = importlib.util.spec_from_file_location("benchmark_run", os.path.join(_BENCHMARKS, "run.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_echo_floor_answers_each_request_with_one_reply_of_the_state_size():
    run = _run_module()
    floor = run.EchoFloor(command_size=32, state_size=152)
    try:
        assert len(floor.round_trips(50)) == 50      # each read exactly 152 bytes, or it would hang
        floor._client.sendall(bytes(31))             # a request cut short gets no reply yet
        floor._client.settimeout(0.2)
        with pytest.raises(TimeoutError):
            floor._client.recv(1)
    finally:
        floor.close()


def test_poll_placements_pin_to_cpus_this_process_may_use():
    run = _run_module()
    allowed = os.sched_getaffinity(0)
    places = run.placements()
    assert places[0] == ("default placement", None, None)      # what a user gets: nothing pinned
    assert places[-1][0] == "one core" and places[-1][1] == places[-1][2]
    for _name, client_cpu, peer_cpu in places[1:]:
        assert {client_cpu, peer_cpu} <= allowed
    assert len(places) == (3 if len(allowed) > 1 else 2)


def test_the_vector_benchmark_times_every_worker_call_of_both_vectors_in_alternating_blocks():
    spec = importlib.util.spec_from_file_location("benchmark_envs", os.path.join(_BENCHMARKS, "envs.py"))
    envs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(envs)
    actions = envs._vector_actions(2, 5, True, __import__("numpy").random.default_rng(0))
    assert actions.shape == (5, 2, 3) and (abs(actions) <= 1).all()
    one, two = envs.bench_vector(4, in_contact=True, block=2, warm_up=1)
    for rate, wall, call, slower in (one, two):
        # a vector step waits for its slower call, which is no shorter than the mean call
        assert rate > 0 and wall >= slower >= call > 0
    assert one[1] == pytest.approx(1e3 / one[0]) and two[1] == pytest.approx(2e3 / two[0])
