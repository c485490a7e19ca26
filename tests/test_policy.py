"""Policy checkpoints: what training writes is what evaluation and deployment read, and bad files
say what is wrong."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from iiwa_envs.policy import FORMAT, PolicyFileError, PolicyNetwork, Scaler, load_policy, save_policy  # noqa: E402


class _Env:
    def __init__(self, size):
        import gymnasium

        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (size,), np.float32)


def _network(seed=0, observation_size=12):
    torch.manual_seed(seed)
    return PolicyNetwork(observation_size, 3, (64, 64))


def test_round_trip_acts_as_the_network_did(tmp_path):
    network = _network()
    scaler = Scaler(np.arange(12.0), np.full(12, 4.0))
    save_policy(str(tmp_path / "p.pt"), network, "libiiwa/HintedExtraction-v0", "ppo", scaler, {"timesteps": 7})
    policy = load_policy(str(tmp_path / "p.pt"))
    observation = np.linspace(-3, 3, 12).astype(np.float32)
    with torch.no_grad():
        expected = network(torch.clamp((torch.tensor(observation) - torch.arange(12.0)) / 2.0, -5, 5)).numpy()
    np.testing.assert_allclose(policy.act(observation), expected, rtol=0, atol=1e-6)
    assert policy.act(observation).shape == (3,) and policy.act(np.stack([observation] * 4)).shape == (4, 3)
    assert policy.env_id == "libiiwa/HintedExtraction-v0" and policy.metadata == {"timesteps": 7}
    assert not (tmp_path / "p.pt.part").exists()


def test_actions_stay_in_the_action_box(tmp_path):
    network = _network(1)
    with torch.no_grad():
        network.layers[-2].bias.fill_(50.0)          # a saturated output layer
    save_policy(str(tmp_path / "p.pt"), network)
    action = load_policy(str(tmp_path / "p.pt")).act(np.full(12, 1e6, np.float32))
    assert np.all(np.abs(action) <= 1.0) and action.dtype == np.float32


def test_observation_size_is_checked_against_the_environment(tmp_path):
    save_policy(str(tmp_path / "p.pt"), _network(observation_size=12), "libiiwa/HintedExtraction-v0")
    policy = load_policy(str(tmp_path / "p.pt"))
    policy.begin(_Env(12))
    with pytest.raises(PolicyFileError, match="12-D observations.*9-D"):
        policy.begin(_Env(9))


def test_bad_files_are_refused_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="no policy checkpoint"):
        load_policy(str(tmp_path / "missing.pt"))
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(PolicyFileError, match="not a policy checkpoint"):
        load_policy(str(tmp_path / "text.pt"))
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(PolicyFileError, match=FORMAT):
        load_policy(str(tmp_path / "other.pt"))
    save_policy(str(tmp_path / "p.pt"), _network())
    record = torch.load(tmp_path / "p.pt", weights_only=True)
    record["hidden"] = [32, 32]
    torch.save(record, tmp_path / "mismatch.pt")
    with pytest.raises(PolicyFileError, match="do not fit"):
        load_policy(str(tmp_path / "mismatch.pt"))


def test_a_pickled_object_is_not_executed(tmp_path):
    class Payload:
        def __reduce__(self):
            return (print, ("executed",))

    torch.save({"format": FORMAT, "x": Payload()}, tmp_path / "evil.pt")
    with pytest.raises(PolicyFileError, match="not a policy checkpoint"):
        load_policy(str(tmp_path / "evil.pt"))


def test_a_checkpoint_given_as_bytes_acts_as_the_file_does(tmp_path):
    """What a cluster's worker receives: the file's bytes, loaded without writing them anywhere."""
    save_policy(str(tmp_path / "p.pt"), _network(2), "libiiwa/HintedExtraction-v0")
    blob = (tmp_path / "p.pt").read_bytes()
    observation = np.linspace(-1, 1, 12).astype(np.float32)
    from_bytes = load_policy("runs/a/best_agent.pt", blob)
    np.testing.assert_array_equal(from_bytes.act(observation), load_policy(str(tmp_path / "p.pt")).act(observation))
    assert from_bytes.name == "best_agent.pt"
    with pytest.raises(PolicyFileError, match="'runs/a/bad.pt' is not a policy checkpoint"):
        load_policy("runs/a/bad.pt", b"not a checkpoint")
