"""The extraction environments (iiwa_envs) end to end: Gymnasium's API, the MDP, physics, determinism,
vectorisation, bad input, rendering, the rollout command, and the real-cell path against the daemon.

Simulated environments run an in-process emulator with the manual clock, so every number here is
simulated time and every episode is reproducible; wall-clock time only bounds waits.
"""

from __future__ import annotations

import re
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import iiwa_envs
from cabinet_emulator.seating import Unreachable
from iiwa_envs.baseline import Baseline, full_length_step
from iiwa_envs.extraction import ExtractionEnv
from iiwa_envs.rollout import main as rollout_main, run_episode
from iiwa_envs.task import ACTION_SCALE, hint_reward
from libiiwa import LibIiwa, LinkError
from libiiwa.transforms import abc_to_matrix

pytestmark = pytest.mark.timeout(180)

# A slot lying sideways, opening towards the robot's left front: reachable, and extracted in about
# ten full steps (travel 99.5 mm).
SIDEWAYS = dict(polar=90.0, azimuth=60.0)
EASY = dict(gap=1.0e-3, friction=0.0, **SIDEWAYS)       # the widest gap, no friction
HARD = dict(gap=0.0, friction=1.0, **SIDEWAYS)          # no clearance, the highest friction
MEDIUM = dict(gap=0.25e-3, friction=0.5, **SIDEWAYS)


@pytest.fixture
def make_env():
    envs = []

    def make(env_id="libiiwa/Extraction-v0", **kwargs):
        env = gymnasium.make(env_id, **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()


def run(env, policy, options=None, seed=0):
    """(observations, rewards, infos, terminated, truncated) of one episode."""
    observation, info = env.reset(seed=seed, options=options)
    observations, rewards, infos = [observation], [], [info]
    policy.begin(env)
    while True:
        observation, reward, terminated, truncated, info = env.step(policy.act(observation))
        observations.append(observation)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), infos, terminated, truncated


class Constant:
    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def begin(self, env):
        pass

    def act(self, observation):
        return self.action


class Along(Constant):
    """A constant action along the episode's opening direction, scaled by ``scale`` (−1: into the base)."""

    def __init__(self, scale):
        self.scale = scale

    def begin(self, env):
        self.action = (self.scale * full_length_step(env.unwrapped.frame.opening_direction)).astype(np.float32)

    def scale_of(self, env):
        """The step along the opening direction, in action units (cm)."""
        return float(self.scale * full_length_step(env.unwrapped.frame.opening_direction) @ env.unwrapped.frame.opening_direction)


# ----------------------------------------------------------------------------------- the API

@pytest.mark.parametrize("env_id", iiwa_envs.ENV_IDS)
def test_gymnasium_env_checker_passes_without_warnings(make_env, env_id):
    env = make_env(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id, size", [("libiiwa/Extraction-v0", 9), ("libiiwa/HintedExtraction-v0", 12)])
def test_spaces_are_as_stated(make_env, env_id, size):
    env = make_env(env_id)
    assert env.observation_space.shape == (size,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (3,) and env.action_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    observation, _ = env.reset(seed=1)
    assert observation.shape == (size,) and observation.dtype == np.float32
    assert env.observation_space.contains(observation)


def test_registered_limit_is_the_thesis_training_episode_and_make_overrides_it(make_env):
    assert gymnasium.spec("libiiwa/Extraction-v0").max_episode_steps == 15
    _, _, infos, terminated, truncated = run(make_env(), Constant([0, 0, 0]), MEDIUM)
    assert truncated and not terminated and len(infos) - 1 == 15
    _, _, infos, terminated, truncated = run(make_env(max_episode_steps=40), Constant([0, 0, 0]), MEDIUM)
    assert truncated and not terminated and len(infos) - 1 == 40


def test_info_reports_the_episode_set_up(make_env):
    env = make_env()
    _, info = env.reset(seed=3, options=MEDIUM)
    for key, value in MEDIUM.items():
        assert info[key] == value
    assert 0 <= info["roll"] < 90 and info["progress"] == pytest.approx(0.0, abs=1e-3)
    _, info = env.reset(seed=3)                   # drawn from the thesis' sets
    assert info["gap"] in iiwa_envs.GAPS and info["friction"] in iiwa_envs.FRICTIONS
    assert 0 <= info["polar"] <= 180 and -90 <= info["azimuth"] <= 90


# ----------------------------------------------------------------------------------- the MDP

def test_observation_window_displacement_and_reward_follow_the_tcp(make_env):
    env = make_env(max_episode_steps=40)
    iiwa = env.unwrapped.iiwa
    observation, _ = env.reset(seed=0, options=EASY)
    start = np.array(iiwa.state().tcp_position)
    policy = Along(0.25)                           # 2.5 mm a step: ~40 steps to get out
    policy.begin(env)
    positions, displacements = [start], []
    for _ in range(20):
        observation, reward, terminated, truncated, info = env.step(policy.act(observation))
        assert not (terminated or truncated)
        positions.append(np.array(iiwa.state().tcp_position))
        displacements.append(observation[3:6])
        # p_t − p_{t−1}, p_t − p_{t−15} (the window is full from step 15 on), ‖p_t − p_0‖
        np.testing.assert_allclose(observation[3:6], positions[-1] - positions[-2], atol=1e-6)
        reference = positions[max(len(positions) - 1 - 15, 0)]
        np.testing.assert_allclose(observation[0:3], positions[-1] - reference, atol=1e-6)
        assert reward == pytest.approx(np.linalg.norm(positions[-1] - start), abs=1e-6)
    # a free cube follows its targets: each step moves it along the slot, by about the step
    # (a compliant arm does not stop dead on its set-point: it runs a little beyond)
    direction = env.unwrapped.frame.opening_direction
    moved = np.array(displacements)
    along = moved @ direction
    assert np.all(along > 0.9 * np.linalg.norm(moved, axis=1))
    assert 0.9 <= np.median(along) / (ACTION_SCALE * float(policy.action @ direction)) <= 1.4


def test_force_observation_is_the_external_force_in_the_base_frame(make_env):
    """A known push on the flange, in the world frame, reads back as that force: the flange-frame
    estimate of the state frame is turned into the base frame with the TCP's rotation."""
    env = make_env(overlay=False)
    emulator = env.unwrapped.cell.emulator
    push = np.array([4.0, -3.0, 2.5])
    emulator.push("flange", [*push, 0.0, 0.0, 0.0])
    observation, _ = env.reset(seed=0, options=dict(gap=5e-3, friction=0.0, **SIDEWAYS))
    np.testing.assert_allclose(observation[6:9], push, atol=1e-3)
    state = env.unwrapped.iiwa.state()
    assert not np.allclose(state.flange_force, push, atol=0.5)      # the flange frame is tilted here
    np.testing.assert_allclose(abc_to_matrix(np.asarray(state.tcp_orientation)) @ state.flange_force, push, atol=1e-3)
    # and the arm yields along the push (Cartesian impedance, a 5 mm gap leaves room)
    observation, *_ = env.step(np.zeros(3))
    assert float(observation[3:6] @ push) > 0.9 * np.linalg.norm(observation[3:6]) * np.linalg.norm(push)


def test_hinted_observation_reward_and_hint_generation(make_env):
    env = make_env("libiiwa/HintedExtraction-v0", hint_angle=15.0)
    senses = set()
    for seed in range(12):
        observation, info = env.reset(seed=seed, options=MEDIUM)
        hint, truth = observation[9:12], env.unwrapped.frame.opening_direction
        assert np.linalg.norm(hint) == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(hint, info["hint"], atol=1e-6)
        cosine = float(hint @ truth)
        # two spherical angles moved by ≤ 15° each: ≤ 21.2° between the axes at the equator
        assert abs(cosine) >= np.cos(np.radians(21.3))
        senses.add(np.sign(cosine))
    assert senses == {-1.0, 1.0}
    # r = w_task · ‖p_t − p_0‖ + w_hint · r_hint(action, hint), the action as clipped
    action = np.array([0.3, -2.0, 0.5])
    observation, reward, *_ = env.step(action)
    task = float(np.linalg.norm(observation[3:6]))
    expected = 1.0 * task + 0.1 * hint_reward(np.clip(action, -1, 1), env.unwrapped.hint)
    assert reward == pytest.approx(expected, abs=1e-6)


def test_hint_is_required_on_a_real_cell_and_a_given_hint_is_used(make_env):
    env = make_env("libiiwa/HintedExtraction-v0")
    observation, _ = env.reset(seed=0, options={**MEDIUM, "hint": [0.0, 0.0, 2.0]})
    np.testing.assert_allclose(observation[9:12], [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="non-zero 3-vector"):
        env.reset(seed=0, options={**MEDIUM, "hint": [0.0, 0.0, 0.0]})


# ----------------------------------------------------------------------------------- physics

def test_baseline_extracts_an_easy_set_up_and_not_a_jammed_one(make_env):
    env = make_env(max_episode_steps=100)
    _, _, easy, terminated, _ = run(env, Baseline(), EASY)
    assert terminated and easy[-1]["stop"] == "extracted" and easy[-1]["progress"] >= 1.0
    # 99.5 mm at up to 1.15 cm a step (the full-length step along this direction): 9 steps at best
    assert 9 <= len(easy) - 1 <= 15
    _, _, hard, _, _ = run(env, Baseline(), HARD)
    assert not hard[-1]["extracted"], "no clearance and μ = 1: the cube jams (here: the force stop)"


@pytest.mark.parametrize("polar, azimuth", [(90.0, 45.0), (150.0, 35.0)])
def test_a_seated_cube_can_be_pulled_out_as_far_as_the_servo_goes(make_env, polar, azimuth):
    """Set-ups whose first seat drives A6 into its limit about 2 cm out of the slot (the servo then
    stops with a motion error, though an IK solved only at a few points of the way out finds the
    elbow swivelled): the seat is checked along the way in the servo's own small steps, so another
    one is taken and the baseline extracts without a motion error."""
    env = make_env(max_episode_steps=100)
    _, _, infos, terminated, _ = run(env, Baseline(), dict(gap=1e-3, friction=0.0, polar=polar, azimuth=azimuth))
    assert terminated and infos[-1]["stop"] == "extracted", infos[-1]["stop"]


def test_a_seat_whose_way_out_grazes_a_joint_limit_is_passed_over_for_one_with_a_margin(make_env):
    """Polar 60°, azimuth 60°: the first seat that passes every check leads A6 within a fraction of
    a degree of its limit on the way out, and the arm, pressed a little off the slot's axis,
    reaches the limit and stops with a motion error near the end (μ 0.5, 1 mm). Another candidate
    keeps a margin and is preferred: the baseline extracts."""
    env = make_env(max_episode_steps=100)
    _, _, infos, terminated, _ = run(env, Baseline(), dict(gap=1e-3, friction=0.5, polar=60.0, azimuth=60.0))
    assert terminated and infos[-1]["stop"] == "extracted", infos[-1]["stop"]


def test_a_push_straight_into_the_base_ends_with_the_force_stop(make_env):
    env = make_env(max_episode_steps=30)
    _, _, infos, terminated, _ = run(env, Along(-1.0), MEDIUM)
    last = infos[-1]
    assert terminated and last["stop"] == "force" and last["force_stop"]
    assert max(last["peak_force"]) >= 60.0 and last["progress"] < 0.01
    # the arm is stopped: it presses no further into the base
    emulator = env.unwrapped.cell.emulator
    before = emulator.arm.tcp_pose()[0]
    emulator.advance(0.5)
    assert np.linalg.norm(emulator.arm.tcp_pose()[0] - before) < 0.5e-3


def test_the_force_limit_decides_the_stop_and_a_steady_press_is_the_spring_force(make_env):
    """Pressing the floor a step s at a time: the set-point is s into the floor at every step, so
    the press settles at K·s (3500 N/m × 3.5 mm = 12 N; a first-contact transient stays below 60 N):
    the thesis' 60 N limit never stops it, a 9 N limit does."""
    env = make_env(max_episode_steps=15, overlay=False)
    observations, _, infos, terminated, truncated = run(env, Along(-0.3), MEDIUM)
    assert truncated and not terminated and not any(info["force_stop"] for info in infos)
    press = float(observations[-1][6:9] @ env.unwrapped.frame.opening_direction)   # the floor pushes the cube out
    step = ACTION_SCALE * abs(Along(-0.3).scale_of(env))                            # 3.5 mm here
    assert press == pytest.approx(3500.0 * step, rel=0.1)
    env = make_env(max_episode_steps=15, overlay=False, force_limit=9.0)
    _, _, infos, terminated, _ = run(env, Along(-0.3), MEDIUM)
    assert terminated and infos[-1]["stop"] == "force" and max(infos[-1]["peak_force"]) >= 9.0


def test_orientation_reachability_is_reported_not_hidden(make_env):
    env = make_env()
    # Opening straight at the robot: the wrist would have to fold closer to the shoulder than A4 allows.
    with pytest.raises(Unreachable, match="A4"):
        env.reset(seed=0, options=dict(gap=0.25e-3, friction=0.5, polar=90.0, azimuth=0.0))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))                  # no episode after a failed reset
    # Drawn orientations are drawn again until reachable, and the draws are counted.
    counts = [env.reset(seed=seed)[1]["resampled"] for seed in range(30)]
    assert any(counts) and all(count < 100 for count in counts)


# ----------------------------------------------------------------------------------- determinism

def test_the_same_seed_gives_the_same_episode_to_the_last_digit(make_env):
    actions = np.random.default_rng(7).uniform(-1, 1, size=(15, 3)).astype(np.float32)

    def episode(env, seed):
        observations, rewards = [env.reset(seed=seed)[0]], []
        for action in actions:
            observation, reward, terminated, truncated, _ = env.step(action)
            observations.append(observation)
            rewards.append(reward)
            if terminated or truncated:
                break
        return np.array(observations), np.array(rewards)

    first, other = make_env(), make_env()
    a = episode(first, 11)
    episode(first, 12)                           # something else in between
    b = episode(first, 11)
    c = episode(other, 11)
    for x, y in ((a, b), (a, c)):
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])
    assert not np.array_equal(episode(other, 12)[0], a[0])


def test_async_vector_env_gives_the_transitions_of_the_same_seeds_one_by_one():
    """Two worker processes, one emulator each, against the same seeds run one after the other in
    this process, autoresets included (Gymnasium's default: the step after an episode ends resets)."""
    seeds, steps = [21, 22], 24
    actions = np.random.default_rng(3).uniform(-1, 1, size=(steps, 2, 3)).astype(np.float32)
    vector = gymnasium.make_vec("libiiwa/Extraction-v0", num_envs=2, vectorization_mode="async")
    try:
        observations, ended = [vector.reset(seed=seeds)[0]], []
        for action in actions:
            observation, _, terminated, truncated, _ = vector.step(action)
            observations.append(observation)
            ended.append(terminated | truncated)
    finally:
        vector.close()
    batch, ended = np.array(observations), np.array(ended)           # (steps + 1, 2, 9), (steps, 2)
    assert ended.any(), "the comparison covers an autoreset"
    for i, seed in enumerate(seeds):
        env = gymnasium.make("libiiwa/Extraction-v0")
        try:
            single, done = [env.reset(seed=seed)[0]], False
            for k in range(steps):
                if done:
                    single.append(env.reset()[0])
                    done = False
                else:
                    observation, _, terminated, truncated, _ = env.step(actions[k, i])
                    single.append(observation)
                    done = terminated or truncated
        finally:
            env.close()
        np.testing.assert_array_equal(batch[:, i], np.array(single))


def test_sync_vector_env_through_make_vec():
    vector = gymnasium.make_vec("libiiwa/HintedExtraction-v0", num_envs=2, vectorization_mode="sync")
    try:
        observation, info = vector.reset(seed=5)
        assert observation.shape == (2, 12)
        observation, reward, terminated, truncated, info = vector.step(np.zeros((2, 3), dtype=np.float32))
        assert observation.shape == (2, 12) and reward.shape == (2,)
    finally:
        vector.close()


# ----------------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("action", [[np.nan, 0, 0], [0, np.inf, 0], [0, 0, -np.inf]])
def test_non_finite_actions_are_refused_and_the_episode_goes_on(make_env, action):
    env = make_env()
    env.reset(seed=0, options=MEDIUM)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array(action))
    env.step(np.zeros(3))


def test_out_of_range_actions_are_clipped_and_said_so(make_env):
    env = make_env(overlay=False)
    env.reset(seed=0, options=EASY)
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.5]))
    assert info["action_clipped"] is False
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 7.0]))
    assert info["action_clipped"] is True
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4))


def test_bad_options_and_settings_are_refused_clearly(make_env):
    env = make_env()
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"gapp": 1e-3})
    with pytest.raises(ValueError, match="gap"):
        env.reset(options={**MEDIUM, "gap": 0.01})         # wider than the walls are built for
    with pytest.raises(ValueError, match="unknown extraction scene option"):
        gymnasium.make("libiiwa/Extraction-v0", scene={"slot_lenght": 0.2})
    with pytest.raises(ValueError, match="stiffness"):
        gymnasium.make("libiiwa/Extraction-v0", stiffness=6000.0)
    with pytest.raises(ValueError, match="task_frame"):
        gymnasium.make("libiiwa/Extraction-v0", task_frame=[0.6, 0, 0.5, 0, 0, 0])


def test_a_lost_link_raises_the_clients_link_error(make_env):
    env = make_env()
    env.reset(seed=0, options=MEDIUM)
    env.unwrapped.cell.emulator.server.stop()
    with pytest.raises(LinkError):
        env.step(np.zeros(3))


# ----------------------------------------------------------------------------------- rendering

def test_rgb_array_rendering_shows_the_scene(make_env):
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0, options=MEDIUM)
    image = env.render()
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    r, g, b = (image[..., i].astype(int) for i in range(3))
    assert ((b > r + 30) & (b > 90)).sum() > 500, "the (blue) base is in the picture"
    assert ((r > 200) & (g > 200) & (b > 200)).sum() > 2000, "and so is the (white) arm"
    assert image.std() > 10
    with pytest.raises(ValueError, match="render_mode"):
        ExtractionEnv(render_mode="ansi")


# ----------------------------------------------------------------------------------- the command

def test_rollout_command_runs_the_baseline_and_reports(capsys):
    assert rollout_main(["--episodes", "2", "--gap", "1", "--friction", "0", "--polar", "90", "--azimuth", "60"]) == 0
    out = capsys.readouterr().out
    assert "completion 2/2 = 100.0 %" in out and "mean steps of the extracted" in out


def test_rollout_command_counts_unreachable_set_ups_as_skipped(capsys):
    assert rollout_main(["--episodes", "1", "--polar", "90", "--azimuth", "0", "--gap", "0.25"]) == 0
    assert "(1 set-ups skipped: unreachable)" in capsys.readouterr().out


def test_run_episode_counts_steps_and_stops(make_env):
    result = run_episode(make_env(max_episode_steps=100), Baseline(), seed=0, options=EASY)
    assert result.extracted and result.stop == "extracted" and 9 <= result.steps <= 15
    assert result.scenario["gap"] == EASY["gap"]


# ----------------------------------------------------------------------------------- a real cell

from test_daemon import daemon  # noqa: E402,F401  (the fixture)

TASK_FRAME = re.compile(r"task frame ([-0-9.,]+) \(mm, degrees\), travel ([0-9.]+) mm")


def test_the_same_environment_runs_against_the_daemon(daemon):
    """The real-cell path: the daemon's extraction scene, the task frame it logs, resets by safe
    standard motions (straight out of the slot, back into the seat) and servo steps, over TCP."""
    d = daemon("--port", "0", "--scene", "extraction", "--scene-option", "gap=0.0005", "--sensor-filter", "0.01")
    match = TASK_FRAME.search(d.log())
    assert match, d.log()
    pose = [float(v) for v in match.group(1).split(",")]
    travel = float(match.group(2)) / 1000.0
    frame = iiwa_envs.TaskFrame.from_pose(pose, travel, degrees=True, millimeters=True)
    iiwa = LibIiwa.connect("127.0.0.1", d.port, timeout=60.0)
    env = gymnasium.make("libiiwa/Extraction-v0", iiwa=iiwa, task_frame=frame, max_episode_steps=30)
    try:
        _, info = env.reset()                        # the daemon starts with the cube seated
        assert abs(info["progress"]) < 0.03 and info["off_axis_m"] < 2e-3, info
        for _ in range(3):
            _, _, terminated, _, info = env.step(full_length_step(frame.opening_direction))
            assert not terminated
        assert info["progress"] > 0.2                # three full steps of about ten
        result = run_episode(env, Baseline())        # its reset starts from where those steps ended
        assert result.extracted and result.steps <= 15, result
        _, info = env.reset()                        # and from outside the slot
        assert abs(info["progress"]) < 0.03 and info["off_axis_m"] < 2e-3, info
    finally:
        env.close()
        iiwa.shutdown()


def test_inline_and_tcp_transports_give_the_same_episode(make_env):
    """The in-process link carries the very frames TCP does: the episodes agree to the last digit."""
    actions = np.random.default_rng(9).uniform(-1, 1, size=(12, 3)).astype(np.float32)
    episodes = []
    for transport in ("inline", "tcp"):
        env = make_env(transport=transport)
        observations = [env.reset(seed=4)[0]]
        observations += [env.step(action)[0] for action in actions]
        episodes.append(np.array(observations))
    np.testing.assert_array_equal(episodes[0], episodes[1])
    with pytest.raises(ValueError, match="transport"):
        gymnasium.make("libiiwa/Extraction-v0", transport="udp")


def test_the_overlay_study_picture_renders_the_slot_scene(tmp_path):
    from examples.overlay_study import picture

    path = tmp_path / "slot.png"
    assert picture.main([str(path)]) == 0
    from matplotlib.image import imread

    image = imread(path)
    assert image.shape[:2] == (450, 800) and image[..., :3].std() > 0.05
