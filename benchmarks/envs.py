"""Speed of the extraction environments (iiwa_envs), each figure beside a baseline of the same run.

    python benchmarks/envs.py            # a table at the end
    python benchmarks/envs.py --quick

1. Steps per second of one environment on one core, in contact (gap 0.25 mm, μ 0.5, a slot lying
   sideways; each action a full step along the slot plus ±1 cm of noise across it, as the overlay
   study's extraction), beside bare ``mj_step`` of the same model from the same states: what the
   physics alone costs for the same simulated time. The ratio is the environment's overhead.
2. AsyncVectorEnv with one and with two worker processes (one emulator each), stepped in
   alternating blocks: total steps per second and the scaling from one to two.
3. One reset (draw a set-up, seat the cube, place base and arm, configure the cabinet through the
   client): median, mean (a few set-ups cost many times the median) and range.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import gymnasium  # noqa: E402
from scenarios import StateLog  # noqa: E402

import iiwa_envs  # noqa: E402,F401
from iiwa_envs.baseline import full_length_step  # noqa: E402
from cabinet_emulator.slotted_base import opening_direction  # noqa: E402

CONTACT = dict(gap=0.25e-3, friction=0.5, polar=90.0, azimuth=60.0)
_CONTACT_DIRECTION = opening_direction(CONTACT["polar"], CONTACT["azimuth"])   # the slot's, base frame
ENV_ID = "libiiwa/Extraction-v0"


def _actions(direction, rng, count):
    across = np.linalg.svd(direction.reshape(1, 3))[2][1:]          # two axes across the slot
    noise = rng.uniform(-1.0, 1.0, size=(count, 2)) @ across
    return (full_length_step(direction) + noise).clip(-1, 1).astype(np.float32)


def bench_steps(steps: int, seed: int = 0):
    """(env steps/s, bare-physics steps/s for the same simulated time, simulated s per step)."""
    env = gymnasium.make(ENV_ID, max_episode_steps=100)
    rng = np.random.default_rng(seed)
    done, elapsed = 0, 0.0
    world = env.unwrapped.cell.emulator.world
    period = 1.0 / 15.0
    ticks_per_step = int(round(period / world.mj_model.opt.timestep))
    log = StateLog(world.mj_model, 200)     # the state after each of the first 200 steps
    while done < steps:
        env.reset(seed=int(rng.integers(2**31)), options=CONTACT)
        actions = _actions(env.unwrapped.frame.opening_direction, rng, 100)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            done += 1
            log.record(world.mj_data, ticks_per_step)
            if terminated or truncated or done >= steps:
                break
        elapsed += time.perf_counter() - start
    # The same model from the same states, under the torques the controller last applied.
    bare, ticks = log.bare_seconds()
    env.close()
    return done / elapsed, ticks / ticks_per_step / bare


class _InContact(gymnasium.Wrapper):
    """Every reset in the benchmark's contact set-up (CONTACT), also the vector's own resets."""

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=seed, options={**CONTACT, **(options or {})})


def _vector_actions(num_envs: int, count: int, in_contact: bool, rng):
    """``count`` vector steps' actions, drawn before the timing (a trainer's policy computes all of
    a step's actions in one batched pass; drawing them one environment at a time here cost the
    vector ≈ 0.07 ms per environment and step): uniform in the action box, or (in contact) the
    scripted extraction of bench_steps along the set-up's slot, with noise across it."""
    if not in_contact:
        return rng.uniform(-1, 1, size=(count, num_envs, 3)).astype(np.float32)
    return _actions(_CONTACT_DIRECTION, rng, count * num_envs).reshape(count, num_envs, 3)


class _Timed(gymnasium.Wrapper):
    """Times its environment's calls in a worker (a step, or the reset that replaces the step
    after an episode's end), written to ``folder`` when the vector closes it."""

    def __init__(self, env, folder: str) -> None:
        super().__init__(env)
        self._folder, self._times = folder, []

    def _timed(self, call, *args, **kwargs):
        start = time.perf_counter()
        result = call(*args, **kwargs)
        self._times.append(time.perf_counter() - start)
        return result

    def step(self, action):
        return self._timed(self.env.step, action)

    def reset(self, **kwargs):
        return self._timed(self.env.reset, **kwargs)

    def close(self) -> None:
        np.save(os.path.join(self._folder, f"calls-{os.getpid()}.npy"), np.array(self._times))
        super().close()


def bench_vector(steps: int, seed: int = 0, in_contact: bool = False, block: int = 25, warm_up: int = 30):
    """AsyncVectorEnv with one and with two workers, both open and stepped in alternating blocks of
    ``block`` vector steps (this VM's speed drifts by tens of per cent within minutes; measured one
    after the other, the ratio reads the drift as much as the scaling). Uniform random actions in
    drawn set-ups (most episodes end in a step or two at the force stop, so two calls in five are
    resets) or ``in_contact``. Untimed first, ``warm_up`` vector steps: a worker's first calls of a
    kind load their compiled code (up to 0.1 s), and lockstep makes the other wait for it. Per
    vector: (env steps/s, wall ms per vector step, the workers' mean ms per call, the mean ms of the
    slower worker's call in each vector step: what lockstep waits for)."""
    with tempfile.TemporaryDirectory() as root:
        vectors, folders = [], []
        try:
            for num_envs in (1, 2):
                folders.append(os.path.join(root, str(num_envs)))
                os.mkdir(folders[-1])
                wrappers = ([_InContact] if in_contact else []) + [functools.partial(_Timed, folder=folders[-1])]
                vectors.append(gymnasium.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="async",
                                                  wrappers=wrappers))
                vectors[-1].reset(seed=seed, options=CONTACT)
            actions = [_vector_actions(vector.num_envs, warm_up + steps, in_contact, np.random.default_rng(seed))
                       for vector in vectors]
            for vector, each in zip(vectors, actions):
                for action in each[:warm_up]:
                    vector.step(action)
            elapsed = [0.0, 0.0]
            for done in range(warm_up, warm_up + steps, block):
                for i, vector in enumerate(vectors):
                    start = time.perf_counter()
                    for action in actions[i][done:done + block]:
                        vector.step(action)
                    elapsed[i] += time.perf_counter() - start
        finally:
            for vector in vectors:
                vector.close()
        results = []
        for vector, folder, seconds in zip(vectors, folders, elapsed):
            # The workers' files (the probe environment make_vec builds in this process calls little).
            calls = [np.load(os.path.join(folder, name)) for name in os.listdir(folder)]
            calls = np.array([c[-steps:] for c in calls if len(c) > steps])
            results.append((vector.num_envs * steps / seconds, 1e3 * seconds / steps, 1e3 * calls.mean(),
                            1e3 * calls.max(axis=0).mean()))
    return results


def bench_reset(count: int, seed: int = 0):
    env = gymnasium.make(ENV_ID)
    env.reset(seed=seed)
    times = []
    for i in range(count):
        start = time.perf_counter()
        env.reset(seed=seed + i + 1)             # drawn set-ups: resampling included
        times.append(time.perf_counter() - start)
    env.close()
    return np.array(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    steps = 300 if args.quick else 1500
    rows = []
    rates = [bench_steps(steps, seed) for seed in range(3)]
    env_rates, bare_rates = np.array([r[0] for r in rates]), np.array([r[1] for r in rates])
    rows.append(("env steps/s, one core, in contact", f"{np.median(env_rates):.0f} "
                 f"({env_rates.min():.0f}-{env_rates.max():.0f})", "≥ 300"))
    rows.append(("  bare mj_step, same simulated time (steps/s)", f"{np.median(bare_rates):.0f}", ""))
    rows.append(("  env ÷ bare physics cost", f"{np.median(bare_rates / env_rates):.2f}×", ""))
    rows.append(("  real-time factor", f"{np.median(env_rates) / 15:.1f}×", "≥ 20×"))
    for in_contact, workload in ((False, "random actions, drawn set-ups"), (True, "in contact, scripted")):
        (one, wall_1, call_1, _), (two, wall, mean, slower) = bench_vector(steps // 3, in_contact=in_contact)
        rows.append((f"AsyncVectorEnv, {workload}: 1 worker (steps/s)", f"{one:.0f}", ""))
        rows.append(("  2 workers (steps/s)", f"{two:.0f}", ""))
        rows.append(("  scaling 1 → 2 workers", f"{two / one:.2f}×", "≥ 1.8×"))
        rows.append(("  1 worker: its call / vector step (ms)", f"{call_1:.2f} / {wall_1:.2f}", ""))
        rows.append(("  2 workers: a worker's call / the slower's / vector step (ms)",
                     f"{mean:.2f} / {slower:.2f} / {wall:.2f}", ""))
        # Where the second worker's vector step is longer than the first's: waiting for the slower
        # of two calls, the calls themselves slower with two running, the vector's own work.
        rows.append(("  2 workers' vector step − 1's = lockstep + calls + vector (ms)",
                     f"{wall - wall_1:.2f} = {slower - mean:.2f} + {mean - call_1:.2f} + "
                     f"{(wall - slower) - (wall_1 - call_1):.2f}", "≤ " + f"{2 * wall_1 / 1.8 - wall_1:.2f}"))
    resets = bench_reset(20 if args.quick else 100)
    rows.append(("reset (ms), median / mean (min-max)", f"{1000 * np.median(resets):.1f} / "
                 f"{1000 * resets.mean():.1f} ({1000 * resets.min():.1f}-{1000 * resets.max():.1f})", ""))
    width = max(len(r[0]) for r in rows)
    print(f"{'figure':<{width}}  {'measured':>22}  goal")
    for name, value, goal in rows:
        print(f"{name:<{width}}  {value:>22}  {goal}")


if __name__ == "__main__":
    main()
