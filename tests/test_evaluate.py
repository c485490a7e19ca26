"""The evaluation command (iiwa_envs.evaluate) and a trained policy's deployment (iiwa_envs.rollout
with a checkpoint): the bookkeeping on tiny grids, the same numbers in this process, on local
processes and on a Dask cluster, resuming, the baseline's completion as physics says, bad input,
and a checkpoint driving the daemon's robot.

Checkpoints here are hand-set networks written with iiwa_envs.policy.save_policy: zero weights and
an output bias, so the policy's action is a known constant (tanh(bias)) whatever it observes.
"""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from iiwa_envs.baseline import full_length_step  # noqa: E402
from iiwa_envs.evaluate import main as evaluate_main  # noqa: E402
from iiwa_envs.evaluation import (  # noqa: E402
    PolicySource, Setting, Setup, Task, Tally, axis_values, episode_seed, orientation_grid, run_task,
)
from iiwa_envs.policy import PolicyNetwork, load_policy, save_policy  # noqa: E402
from iiwa_envs.rollout import main as rollout_main  # noqa: E402

pytestmark = pytest.mark.timeout(240)

# A tiny grid: polar 90° with azimuth 0° (opening straight at the robot: the wrist cannot fold
# that far, unreachable) and 60° (reachable, extracted by full steps in about ten).
TINY = ["--polar", "90", "--azimuth", "0,60", "--gaps", "1", "--frictions", "0,0.5", "--max-steps", "14"]


def constant_checkpoint(path, action, observation_size=9, env_id="libiiwa/Extraction-v0") -> str:
    """A checkpoint whose policy always acts ``action`` (each component in (−1, 1))."""
    network = PolicyNetwork(observation_size, 3, (8, 8))
    with torch.no_grad():
        for parameter in network.parameters():
            parameter.zero_()
        network.layers[-2].bias.copy_(torch.atanh(torch.tensor(action, dtype=torch.float32)))
    save_policy(str(path), network, env_id, "ppo")
    return str(path)


def read_csv(path):
    with open(path) as f:
        return {(r["policy"], r["friction"], r["gap_mm"]): r for r in csv.DictReader(f)}


def records(out):
    with open(out / "episodes.jsonl") as f:
        return sorted((json.loads(line) for line in f), key=lambda r: r["key"])


# ------------------------------------------------------------------------------ the grid

def test_the_thesis_grid_counts_648_with_one_end_of_each_range_left_out_and_703_with_both():
    polar, azimuth = axis_values(0, 180, 10, closed=False), axis_values(-90, 90, 5, closed=False)
    assert (len(polar), len(azimuth), len(orientation_grid(polar, azimuth))) == (18, 36, 648)
    assert polar[0] == 0 and polar[-1] == 170 and azimuth[0] == -90 and azimuth[-1] == 85
    closed = orientation_grid(axis_values(0, 180, 10, True), axis_values(-90, 90, 5, True))
    assert len(closed) == 703 and (180.0, 90.0) in closed
    assert axis_values(0, 180, 40, closed=False) == [0, 40, 80, 120, 160]   # 180 is not on this grid anyway
    assert axis_values(90, 90, 10, closed=False) == [90]
    assert all(v == round(v) for v in axis_values(0, 180, 10, True))        # no 0.30000000000000004


def test_settings_parse_values_and_ranges():
    assert Setting.parse("0.25", 1e-3) == Setting(0.25e-3, 0.25e-3) and Setting.parse("0.25", 1e-3).fixed
    wide = Setting.parse("0.1:0.5")
    assert not wide.fixed and wide.label() == "0.1:0.5"
    for bad in ("x", "0.5:0.1", "-1", "nan"):
        with pytest.raises(ValueError):
            Setting.parse(bad)


def test_tally_counts_completion_over_the_episodes_run_and_skipped_cells_apart():
    t = Tally()
    for record in ([{"skipped": "A4", "extracted": False, "stop": None, "steps": 0, "peak_force": 0.0}] * 2
                   + [{"skipped": None, "extracted": True, "stop": "extracted", "steps": s, "peak_force": 20.0} for s in (9, 12)]
                   + [{"skipped": None, "extracted": False, "stop": "force", "steps": 1, "peak_force": 63.0},
                      {"skipped": None, "extracted": False, "stop": None, "steps": 100, "peak_force": 5.0}]):
        t.add(record)
    assert (t.cells, t.skipped, t.episodes, t.extracted) == (6, 2, 4, 2)
    assert t.completion == 0.5 and t.mean_steps_extracted == 10.5
    assert (t.force_stops, t.step_limit, t.motion_errors, t.peak_force) == (1, 1, 0, 63.0)
    assert math.isnan(Tally().completion)


def test_a_cells_seed_is_its_set_up_s_alone():
    g, f = Setting(1e-3, 1e-3), Setting(0.0, 0.5)
    assert episode_seed(0, 90, 60, g, f) == episode_seed(0, 90.0, 60.0, g, f)
    assert len({episode_seed(0, 90, a, g, f) for a in range(-90, 90, 5)}) == 36
    assert episode_seed(1, 90, 60, g, f) != episode_seed(0, 90, 60, g, f)


# ------------------------------------------------------------------------------ bookkeeping

def test_completion_is_counted_right_and_skipped_orientations_are_counted(tmp_path, capsys):
    still = constant_checkpoint(tmp_path / "still.pt", [0.0, 0.0, 0.0])        # never moves: never extracts
    out = tmp_path / "eval"
    assert evaluate_main(["--policy", still, "--out", str(out), "--workers", "0", *TINY]) == 0
    table = read_csv(out / "completion.csv")
    assert set(table) == {(p, mu, "1") for p in ("still.pt", "baseline") for mu in ("0", "0.5")}
    for mu in ("0", "0.5"):
        # one cell per orientation: azimuth 0° is skipped (unreachable), 60° runs
        base, still_row = table[("baseline", mu, "1")], table[("still.pt", mu, "1")]
        assert (base["cells"], base["skipped"], base["episodes"], base["extracted"]) == ("2", "1", "1", "1")
        assert float(base["completion"]) == 1.0 and 9 <= float(base["mean_steps_extracted"]) <= 14
        assert (still_row["episodes"], still_row["extracted"], still_row["step_limit"]) == ("1", "0", "1")
        assert float(still_row["completion"]) == 0.0 and still_row["mean_steps_extracted"] == ""
    # the records are the episodes run_episode gives for the same cells and seeds
    by_key = {r["key"]: r for r in records(out)}
    assert len(by_key) == 8
    setup = Setup(env_options=(("force_limit", 60.0), ("overlay", True)), max_steps=14)
    direct = run_task(Task(PolicySource.baseline(), setup, 90.0, 60.0, ((Setting(1e-3, 1e-3), Setting(0.5, 0.5)),)))
    assert direct[0]["key"] == "baseline|90|60|1|0.5"
    assert {k: v for k, v in direct[0].items()} == by_key["baseline|90|60|1|0.5"]
    assert "A4" in by_key["baseline|90|0|1|0.5"]["skipped"]
    report = (out / "completion.md").read_text()
    assert "1 of 2 orientations unreachable in every cell" in report and "2 of 4 cells skipped" in report
    assert re.search(r"\n\s+90\s+w#\n", report), report        # the reachability map
    out_text = capsys.readouterr().out
    assert "baseline: completion 2/2 = 100.0 %" in out_text and "still.pt: completion 0/2 = 0.0 %" in out_text
    for figure in ("completion_friction_gap.png", "completion_orientations.png"):
        from matplotlib.image import imread

        assert imread(out / figure).std() > 0.05         # a picture, not a blank canvas


def test_a_hinted_checkpoint_runs_on_its_own_environment_and_the_baseline_on_the_unhinted_one(tmp_path):
    hinted = constant_checkpoint(tmp_path / "hinted.pt", [0.0, 0.0, 0.0], 12, "libiiwa/HintedExtraction-v0")
    out = tmp_path / "eval"
    assert evaluate_main(["--policy", hinted, "--out", str(out), "--workers", "0", "--no-figures", *TINY]) == 0
    table = read_csv(out / "completion.csv")
    assert table[("hinted.pt", "0", "1")]["env_id"] == "libiiwa/HintedExtraction-v0"
    assert table[("baseline", "0", "1")]["env_id"] == "libiiwa/Extraction-v0"
    assert table[("baseline", "0", "1")]["extracted"] == "1" and table[("hinted.pt", "0", "1")]["extracted"] == "0"
    config = json.loads((out / "config.json").read_text())["policies"]
    assert len(config["hinted.pt"]["checkpoint_sha256"]) == 64 and config["baseline"]["checkpoint_sha256"] is None
    # the same label for another file: refused, the folder's results are another policy's
    constant_checkpoint(tmp_path / "hinted.pt", [0.0, 0.1, 0.0], 12, "libiiwa/HintedExtraction-v0")
    assert evaluate_main(["--policy", hinted, "--out", str(out), "--workers", "0", "--no-figures", *TINY]) == 2


def test_local_processes_and_a_dask_cluster_give_the_same_numbers(tmp_path):
    """The baseline and a checkpoint as training writes them (random weights, an observation
    scaler), whose bytes go to the workers with each task: the same records, to the last digit."""
    from dask_processes import dask_cluster
    from iiwa_envs.policy import Scaler

    torch.manual_seed(3)
    scaler = Scaler(np.zeros(12), np.r_[np.full(6, 1e-4), np.full(3, 100.0), np.ones(3)])
    save_policy(str(tmp_path / "random.pt"), PolicyNetwork(12, 3, (64, 64)), "libiiwa/HintedExtraction-v0", "ppo", scaler)
    args = ["--policy", str(tmp_path / "random.pt"), *TINY, "--azimuth", "0,60,90", "--frictions", "0,1", "--gaps", "0,1"]
    outs = {name: tmp_path / name for name in ("here", "local", "dask")}
    assert evaluate_main([*args, "--out", str(outs["here"]), "--workers", "0", "--no-figures"]) == 0
    assert evaluate_main([*args, "--out", str(outs["local"]), "--workers", "2", "--no-figures"]) == 0
    with dask_cluster(tmp_path / "logs", workers=1) as cluster:
        assert evaluate_main([*args, "--out", str(outs["dask"]), "--scheduler", cluster.address, "--no-figures"]) == 0
    expected = records(outs["here"])
    assert len(expected) == 24 and sum(r["skipped"] is not None for r in expected) == 8
    assert {r["policy"] for r in expected} == {"random.pt", "baseline"}
    assert all(1 <= r["steps"] <= 14 for r in expected if r["skipped"] is None)
    for name in ("local", "dask"):
        assert records(outs[name]) == expected, name
        assert (outs[name] / "completion.csv").read_text() == (outs["here"] / "completion.csv").read_text()


def test_a_rerun_skips_the_cells_done_and_refuses_another_set_up(tmp_path, capsys):
    out = tmp_path / "eval"
    args = ["--policy", "baseline", "--out", str(out), "--workers", "0", "--no-figures", *TINY]
    assert evaluate_main(args) == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4
    # a run killed mid-write leaves a cut line: that cell runs again, the others are kept
    (out / "episodes.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:25])
    capsys.readouterr()
    assert evaluate_main(args) == 0
    assert "3 already in" in capsys.readouterr().err
    assert evaluate_main(args) == 0
    assert "4 already in" in capsys.readouterr().err
    assert read_csv(out / "completion.csv")[("baseline", "0", "1")]["extracted"] == "1"
    # more cells of the same set-up are added; another set-up in the same folder is refused
    assert evaluate_main([*args, "--frictions", "0,0.5,1"]) == 0
    assert "4 already in" in capsys.readouterr().err
    assert evaluate_main([*args, "--max-steps", "20"]) == 2
    assert "another set-up" in capsys.readouterr().err


def test_the_set_up_on_the_command_line_reaches_the_scene_and_ranges_are_drawn_per_episode(tmp_path):
    """A base half as long (50 mm: 49.5 mm of travel instead of 99.5) takes about half the steps; a
    friction range is drawn per episode from the cell's seed, the same draw for every policy."""
    still = constant_checkpoint(tmp_path / "still.pt", [0.0, 0.0, 0.0])
    steps = {}
    for length in ("100", "50"):
        out = tmp_path / length
        assert evaluate_main(["--policy", still, "--out", str(out), "--workers", "0", "--no-figures",
                              "--polar", "90", "--azimuth", "45,60", "--gaps", "1", "--frictions", "0:1",
                              "--base-length", length, "--max-steps", "14"]) == 0
        runs = records(out)
        config = json.loads((out / "config.json").read_text())
        assert config["setup"]["scene"]["slot_length"] == pytest.approx(int(length) / 1000)
        drawn = {r["policy"]: r["drawn"]["friction"] for r in runs if r["azimuth"] == 60}
        assert drawn["baseline"] == drawn["still.pt"] and 0 <= drawn["baseline"] <= 1
        assert len({r["drawn"]["friction"] for r in runs if r["policy"] == "baseline"}) == 2
        steps[length] = [r["steps"] for r in runs if r["policy"] == "baseline" and r["extracted"]]
        assert read_csv(out / "completion.csv")[("baseline", "0:1", "1")]["cells"] == "2"
    assert steps["100"] and steps["50"]
    assert max(steps["50"]) < min(steps["100"])
    assert np.mean(steps["50"]) == pytest.approx(np.mean(steps["100"]) * 49.5 / 99.5, abs=1.5)


# ------------------------------------------------------------------------------ physics

def test_the_baseline_extracts_every_easy_set_up_and_fewer_hard_ones(tmp_path):
    """Easy: a 1 mm gap without friction. A frictionless wall pushes only along its normal, across
    the slot, so nothing holds the cube back along the slot, and full steps along the true direction
    bring it out wherever the arm can follow: every reachable cell is extracted, each within the
    travel (99.5 mm) over the shortest full step along the axis (1 cm), plus a few steps for the
    compliant arm to catch up. Hard: no clearance and μ = 1: any side load of the impedance's and
    the overlay's presses the cube on a wall and Coulomb friction resists the pull with all of that
    load; with a zero gap the cube cannot turn free of a wedge, so some pulls jam."""
    out = tmp_path / "eval"
    assert evaluate_main(["--policy", "baseline", "--out", str(out), "--workers", "0", "--no-figures",
                          "--polar", "90,120,150", "--azimuth=-60,60", "--gaps", "0,1", "--frictions", "0,1",
                          "--max-steps", "20"]) == 0
    table = read_csv(out / "completion.csv")
    easy, hard = table[("baseline", "0", "1")], table[("baseline", "1", "0")]
    assert int(easy["episodes"]) == int(hard["episodes"]) >= 4
    assert float(easy["completion"]) == 1.0
    assert float(easy["mean_steps_extracted"]) <= math.ceil(99.5 / 10) + 3
    assert float(hard["completion"]) < float(easy["completion"])
    jammed = [r for r in records(out) if r["key"].endswith("|0|1") and r["skipped"] is None and not r["extracted"]]
    assert jammed and all(r["stop"] == "force" and r["peak_force"] >= 60.0 for r in jammed)


# ------------------------------------------------------------------------------ bad input

def test_bad_input_gives_a_clear_error(tmp_path, capsys):
    out = str(tmp_path / "eval")
    hinted = constant_checkpoint(tmp_path / "hinted.pt", [0.0, 0.5, 0.0], 12, "libiiwa/HintedExtraction-v0")
    assert evaluate_main(["--policy", hinted, "--env", "libiiwa/Extraction-v0", "--out", out, *TINY]) == 2
    assert "12-D observations" in capsys.readouterr().err and not (tmp_path / "eval").exists()
    with pytest.raises(SystemExit) as exit_:
        evaluate_main(["--policy", str(tmp_path / "missing.pt"), "--out", out, *TINY])
    assert exit_.value.code == 2 and "no policy checkpoint" in capsys.readouterr().err
    (tmp_path / "text.pt").write_text("weights")
    with pytest.raises(SystemExit):
        evaluate_main(["--policy", str(tmp_path / "text.pt"), "--out", out, *TINY])
    assert "not a policy checkpoint" in capsys.readouterr().err
    # opening upwards: the wrist would have to be beyond the arm's reach for every one of these
    assert evaluate_main(["--policy", "baseline", "--out", out, "--polar", "0,10", "--azimuth=-30,0,30"]) == 2
    err = capsys.readouterr().err
    assert "none of the 6 orientations of the grid can be reached" in err and not (tmp_path / "eval").exists()
    for option in (["--gaps", "0.5:0.1"], ["--frictions", "x"], ["--polar-range", "180,0"],
                   ["--scene-option", "no_such=1"], ["--max-steps", "0"]):
        try:
            code = evaluate_main(["--policy", "baseline", "--out", out, "--workers", "0", *TINY, *option])
        except SystemExit as error:
            code = error.code
        assert code == 2, option
        assert "error" in capsys.readouterr().err, option


# ------------------------------------------------------------------------------ deployment

def test_a_checkpoint_acts_in_the_rollout_command_and_its_actions_stay_in_the_box(tmp_path, capsys):
    direction = np.array([-0.5, math.sqrt(3) / 2, 0.0])                      # polar 90°, azimuth 60°
    along = constant_checkpoint(tmp_path / "along.pt", 0.99 * full_length_step(direction))
    assert rollout_main(["--policy", along, "--episodes", "1", "--gap", "1", "--friction", "0",
                         "--polar", "90", "--azimuth", "60"]) == 0
    assert "completion 1/1 = 100.0 %" in capsys.readouterr().out
    action = load_policy(along).act(np.full(9, 1e3, np.float32))
    assert action.shape == (3,) and np.all(np.abs(action) < 1.0)
    hinted = constant_checkpoint(tmp_path / "hinted.pt", [0.0, 0.5, 0.0], 12, "libiiwa/HintedExtraction-v0")
    assert rollout_main(["--policy", hinted, "--env", "libiiwa/Extraction-v0", "--episodes", "1"]) == 2
    assert "12-D observations" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rollout_main(["--policy", str(tmp_path / "missing.pt")])
    assert "no policy checkpoint" in capsys.readouterr().err


from test_daemon import daemon  # noqa: E402,F401  (the fixture)

TASK_FRAME = re.compile(r"task frame ([-0-9.,]+) \(mm, degrees\), travel ([0-9.]+) mm")


def test_a_checkpoint_extracts_on_the_daemon_through_the_client(daemon, tmp_path, capsys):
    """Deployment: the rollout command drives the daemon's robot with a checkpoint, as it would a
    cabinet: safe resets, servo steps paced by the wall clock, the 60 N stops, the overlay."""
    d = daemon("--port", "0", "--scene", "extraction", "--scene-option", "gap=0.0005", "--sensor-filter", "0.01")
    match = TASK_FRAME.search(d.log())
    assert match, d.log()
    pose = [float(v) for v in match.group(1).split(",")]
    from iiwa_envs import TaskFrame

    frame = TaskFrame.from_pose(pose, float(match.group(2)) / 1000, degrees=True, millimeters=True)
    along = constant_checkpoint(tmp_path / "along.pt", 0.99 * full_length_step(frame.opening_direction))
    report = tmp_path / "episodes.json"
    assert rollout_main(["--policy", along, "--connect", f"127.0.0.1:{d.port}", "--task-frame", match.group(1),
                         "--travel", match.group(2), "--episodes", "2", "--max-steps", "30", "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "completion 2/2 = 100.0 %" in out and "peak flange force" in out
    episodes = json.loads(report.read_text())["episodes"]
    # 99.5 mm at 0.99 × the full step along this direction (1.40 cm): 8 steps at best, more under load
    assert all(e["extracted"] and 7 <= e["steps"] <= 20 and e["peak_force"] < 60.0 for e in episodes), episodes
    # and the baseline, which knows the true direction, does the same there
    assert rollout_main(["--policy", "baseline", "--connect", f"127.0.0.1:{d.port}", "--task-frame", match.group(1),
                         "--travel", match.group(2), "--episodes", "1", "--max-steps", "30"]) == 0
    assert "completion 1/1 = 100.0 %" in capsys.readouterr().out
    # a policy that pushes into the base is stopped by the 60 N stop, not by the base
    push = constant_checkpoint(tmp_path / "push.pt", -0.99 * full_length_step(frame.opening_direction))
    assert rollout_main(["--policy", push, "--connect", f"127.0.0.1:{d.port}", "--task-frame", match.group(1),
                         "--travel", match.group(2), "--episodes", "1", "--max-steps", "10", "--json", str(report)]) == 0
    assert "completion 0/1 = 0.0 %" in capsys.readouterr().out
    (episode,) = json.loads(report.read_text())["episodes"]
    assert episode["stop"] == "force" and episode["peak_force"] >= 60.0 and episode["progress"] < 0.01, episode
