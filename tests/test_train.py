"""python -m iiwa_envs.train: a smoke training on 2 emulators writes what it promises, its policy
acts in the action space as the skrl agent's mean did, a run resumes, stops cleanly on its time
limit and on Ctrl-C, and bad input is refused with a clear message."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("skrl")
pytest.importorskip("matplotlib")

import gymnasium  # noqa: E402

import iiwa_envs  # noqa: E402,F401
from iiwa_envs import train  # noqa: E402
from iiwa_envs.agents import DEFAULTS, make_agent  # noqa: E402
from iiwa_envs.policy import load_policy  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HINTED = "libiiwa/HintedExtraction-v0"


def _config(run):
    with open(os.path.join(run, "config.json")) as f:
        return json.load(f)


def _episodes(run):
    with open(os.path.join(run, "episodes.csv")) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    run = str(tmp_path_factory.mktemp("train") / "ppo")
    code = train.main(["--env", HINTED, "--agent", "ppo", "--envs", "2", "--timesteps", "64", "--out", run,
                       "--checkpoint-interval", "32", "--seed", "3"])
    return run, code


def test_a_smoke_training_writes_checkpoints_config_logs_and_curve(ppo_run):
    run, code = ppo_run
    assert code == 0
    config = _config(run)
    assert config["env"] == HINTED and config["agent"] == "ppo" and config["max_episode_steps"] == 15
    assert config["agent_settings"] == DEFAULTS["ppo"]           # the thesis' table 6.2 unless told otherwise
    assert config["skrl"]["mini_batches"] == 8 and config["skrl"]["time_limit_bootstrap"] is True
    (segment,) = config["segments"]
    assert segment["reached_timestep"] == 64 and segment["stopped_by"] == "timesteps" and segment["envs"] == 2
    names = set(os.listdir(os.path.join(run, "checkpoints")))
    assert {"agent_32.pt", "agent_64.pt", "best_agent.pt", "last_agent.pt", "resume.pt"} <= names
    with open(os.path.join(run, "learning_curve.png"), "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert any(name.startswith("events.out.tfevents") for name in os.listdir(os.path.join(run, "tensorboard")))
    rows = _episodes(run)
    # 128 transitions; every episode ends by a stop or at the 15-step limit, and is counted once
    assert rows and sum(int(r["length"]) for r in rows) <= 128
    assert all(1 <= int(r["length"]) <= 15 for r in rows)
    assert all(r["stop"] in ("extracted", "force", "motion_error", "step limit") for r in rows)
    assert all(int(r["length"]) == 15 for r in rows if r["stop"] == "step limit")
    assert segment["episodes_finished"] == len(rows)


def test_the_best_checkpoint_loads_and_acts_in_the_action_space(ppo_run):
    run, _ = ppo_run
    policy = load_policy(os.path.join(run, "checkpoints", "best_agent.pt"))
    assert policy.env_id == HINTED and policy.agent == "ppo"
    assert policy.metadata["timestep"] in (32, 64) and policy.metadata["transitions"] == 2 * policy.metadata["timestep"]
    env = gymnasium.make(HINTED)
    try:
        observation, _ = env.reset(seed=11)
        policy.begin(env)
        for _ in range(3):
            action = policy.act(observation)
            assert env.action_space.contains(action)
            observation, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    finally:
        env.close()


def test_the_saved_policy_is_the_agents_mean_action_with_its_observation_scaling(ppo_run):
    """last_agent.pt and resume.pt are written at the same timestep: the deployable file must act
    exactly as skrl's policy mean behind skrl's running scaler."""
    run, _ = ppo_run
    env = gymnasium.make(HINTED)
    agent = make_agent("ppo", env.observation_space, env.action_space, 2, DEFAULTS["ppo"], run, 0)
    env.close()
    record = torch.load(os.path.join(run, "checkpoints", "resume.pt"), weights_only=True)
    assert record["format"] == train.RESUME_FORMAT and record["timestep"] == 64
    train._load_agent_state(agent, record["agent"])
    scaler = agent._observation_preprocessor
    assert float(scaler.current_count) > 1          # it learnt the observations' scale
    rng = np.random.default_rng(0)
    mean = scaler.running_mean.numpy()
    std = np.sqrt(scaler.running_variance.numpy())
    observations = (mean + std * rng.normal(0, 2, (64, mean.size))).astype(np.float32)  # some clipped at 5 σ
    with torch.no_grad():
        _, outputs = agent.policy.act({"observations": scaler(torch.as_tensor(observations))}, role="policy")
    policy = load_policy(os.path.join(run, "checkpoints", "last_agent.pt"))
    np.testing.assert_allclose(policy.act(observations), outputs["mean_actions"].numpy(), rtol=0, atol=1e-5)


def test_a_run_resumes_where_it_stopped(ppo_run):
    run, _ = ppo_run
    before = torch.load(os.path.join(run, "checkpoints", "resume.pt"), weights_only=True)
    rows_before = len(_episodes(run))
    assert train.main(["--resume", run, "--timesteps", "80", "--checkpoint-interval", "16"]) == 0
    config = _config(run)
    first, second = config["segments"]
    assert second["from_timestep"] == 64 and second["reached_timestep"] == 80 and second["envs"] == 2
    assert second["seed"] != first["seed"]                 # fresh episodes, not a replay
    after = torch.load(os.path.join(run, "checkpoints", "resume.pt"), weights_only=True)
    assert after["timestep"] == 80
    # the scaler went on counting from the saved state, the optimiser from its saved steps
    count = lambda r: float(r["agent"]["observation_preprocessor"]["current_count"])  # noqa: E731
    steps = lambda r: max(float(s["step"]) for s in r["agent"]["optimizer"]["state"].values())  # noqa: E731
    assert count(after) > count(before) and steps(after) == steps(before) + 8 * 8   # one update
    rows = _episodes(run)
    assert len(rows) > rows_before and all(int(r["timestep"]) >= 64 for r in rows[rows_before:])
    assert load_policy(os.path.join(run, "checkpoints", "last_agent.pt")).metadata["transitions"] == 160


def test_sac_trains_too(tmp_path):
    run = str(tmp_path / "sac")
    assert train.main(["--env", "libiiwa/Extraction-v0", "--agent", "sac", "--envs", "2", "--timesteps", "24",
                       "--out", run, "--set", "learning_starts=8", "--set", "batch_size=16"]) == 0
    assert _config(run)["agent_settings"]["batch_size"] == 16
    record = torch.load(os.path.join(run, "checkpoints", "resume.pt"), weights_only=True)
    assert {"critic_1", "target_critic_2", "log_entropy_coefficient"} <= set(record["agent"])
    policy = load_policy(os.path.join(run, "checkpoints", "best_agent.pt"))
    assert policy.agent == "sac" and policy.observation_size == 9
    assert np.all(np.abs(policy.act(np.zeros(9, np.float32))) <= 1)


def test_the_time_limit_stops_cleanly_and_writes_everything(tmp_path):
    run = str(tmp_path / "limited")
    assert train.main(["--envs", "1", "--timesteps", "100000", "--time-limit", "0.0001", "--out", run]) == 0
    (segment,) = _config(run)["segments"]
    assert segment["stopped_by"] == "time limit" and 1 <= segment["reached_timestep"] < 100000
    for name in ("best_agent.pt", "last_agent.pt", "resume.pt"):
        assert os.path.isfile(os.path.join(run, "checkpoints", name))
    assert load_policy(os.path.join(run, "checkpoints", "last_agent.pt")).metadata["stopped_by"] == "time limit"


def test_ctrl_c_stops_cleanly_and_writes_everything(tmp_path):
    run = str(tmp_path / "interrupted")
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    process = subprocess.Popen([sys.executable, "-m", "iiwa_envs.train", "--envs", "1", "--timesteps", "100000",
                                "--checkpoint-interval", "2", "--out", run], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        first = os.path.join(run, "checkpoints", "agent_2.pt")
        give_up = time.monotonic() + 120            # a hang guard, not a measurement
        while not os.path.exists(first) and process.poll() is None and time.monotonic() < give_up:
            time.sleep(0.1)
        assert os.path.exists(first), process.communicate()[0].decode()[-2000:]
        os.killpg(process.pid, signal.SIGINT)       # what Ctrl-C does: the whole foreground group
        output = process.communicate(timeout=120)[0].decode()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, output[-2000:]
    (segment,) = _config(run)["segments"]
    assert segment["stopped_by"] == "interrupted" and segment["reached_timestep"] >= 2
    assert load_policy(os.path.join(run, "checkpoints", "last_agent.pt")).metadata["timestep"] == segment["reached_timestep"]


@pytest.mark.parametrize("argv, message", [
    (["--env", "libiiwa/NoSuchTask-v0"], "unknown environment"),
    (["--set", "rollout=32"], "has no setting"),
    (["--set", "hidden=[0]"], "hidden layer sizes"),
    (["--env-option", "stiffnes=100"], "does not take"),
    (["--env-option", "stiffness=9000"], "does not take"),
])
def test_bad_input_is_refused_before_anything_runs(tmp_path, capsys, argv, message):
    run = tmp_path / "run"
    assert train.main(argv + ["--timesteps", "10", "--out", str(run)]) == 2
    assert message in capsys.readouterr().err
    assert not run.exists()


def test_bad_command_lines_and_runs_are_refused(tmp_path, capsys):
    for argv in (["--envs", "0", "--timesteps", "5"], ["--timesteps", "-5"], ["--timesteps", "5", "--time-limit", "nan"],
                 ["--agent", "dqn", "--timesteps", "5"], ["--timesteps", "5", "--env-option", "no-equals"]):
        with pytest.raises(SystemExit) as stopped:
            train.main(argv + ["--out", str(tmp_path / "x")])
        assert stopped.value.code == 2
    capsys.readouterr()
    checks = [
        (["--timesteps", "5"], "give --out"),
        (["--resume", str(tmp_path / "missing"), "--timesteps", "5"], "no such run"),
        (["--resume", str(tmp_path), "--timesteps", "5"], "no config.json"),
    ]
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "notes.txt").write_text("keep me")
    checks.append((["--out", str(occupied), "--timesteps", "5"], "is not empty"))
    for argv, message in checks:
        assert train.main(argv) == 2
        assert message in capsys.readouterr().err
    assert (occupied / "notes.txt").read_text() == "keep me"


def test_a_resume_that_would_change_the_run_is_refused(ppo_run, capsys):
    run, _ = ppo_run
    reached = _config(run)["segments"][-1]["reached_timestep"]
    for argv, message in ((["--timesteps", str(reached)], "is at timestep"),
                          (["--timesteps", "500", "--agent", "sac"], "differs from the run's"),
                          (["--timesteps", "500", "--set", "rollouts=8"], "keeps its agent settings"),
                          (["--timesteps", "500", "--out", run + "-elsewhere"], "in its own directory")):
        assert train.main(["--resume", run] + argv) == 2
        assert message in capsys.readouterr().err
    assert _config(run)["segments"][-1]["reached_timestep"] == reached


def test_the_learning_curve_is_the_trailing_mean_of_the_episodes(ppo_run, tmp_path, capsys):
    from iiwa_envs import curves

    values = np.random.default_rng(1).normal(size=250)
    expected = [values[max(0, i - 99):i + 1].mean() for i in range(250)]
    np.testing.assert_allclose(curves.trailing_mean(values), expected, rtol=1e-12, atol=1e-12)
    run, _ = ppo_run
    data = curves.read_episodes(os.path.join(run, "episodes.csv"))
    assert len(data["return"]) == len(_episodes(run)) and set(np.unique(data["extracted"])) <= {0.0, 1.0}
    out = str(tmp_path / "both.png")
    assert curves.main([f"hinted={run}", run, "--out", out]) == 0
    with open(out, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        curves.main([str(tmp_path / "not-a-run"), "--out", out])
    assert "no episodes.csv" in capsys.readouterr().err
