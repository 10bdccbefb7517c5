"""tools/train_ant_expert.py (the directional D4RL-ant policy) and the AntMaze data it steers in tools/make_maze_dataset.py."""

import dataclasses
import os
import signal
import subprocess
import sys
import time

import numpy as np
import torch
from conftest import REPO, import_script, run_script

import tasks  # noqa: E402  (the repository is on sys.path via conftest)

TINY = ["--total-timesteps", 900, "--learning-starts", 256, "--checkpoint-frequency", 200, "--episode-length", 150,
        "--hidden-dim", 32, "--eval-frequency", 450, "--eval-episodes", 1, "--log-frequency", 300]  # fmt: skip


def train(out_dir, *extra, cwd, check=True):
    return run_script(
        "tools/train_ant_expert.py", "--out-dir", out_dir, *TINY, *extra, cwd=cwd, check=check
    )


def test_a_killed_training_resumes_to_the_same_actor(tmp_path):
    train(tmp_path / "full", cwd=tmp_path)
    process = subprocess.Popen([sys.executable, str(REPO / "tools/train_ant_expert.py"), "--out-dir", str(tmp_path / "killed"),
                                *map(str, TINY)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    deadline = time.time() + 300
    while (
        not (tmp_path / "killed" / "checkpoint.pt").exists()
        and time.time() < deadline
        and process.poll() is None
    ):
        time.sleep(0.05)
    assert process.poll() is None, "the training ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (tmp_path / "killed" / "actor.pt").exists()
    result = train(tmp_path / "killed", "--resume", cwd=tmp_path)
    assert "resumed from" in result.stdout
    full = torch.load(tmp_path / "full" / "actor.pt")["actor"]
    resumed = torch.load(tmp_path / "killed" / "actor.pt")["actor"]
    assert full.keys() == resumed.keys() and all(
        torch.equal(full[key], resumed[key]) for key in full
    )


def test_training_refuses_to_clobber_or_resume_another_setting(tmp_path):
    train(tmp_path / "run", "--total-timesteps", 400, cwd=tmp_path)
    again = train(tmp_path / "run", "--total-timesteps", 400, cwd=tmp_path, check=False)
    assert again.returncode == 2 and "pass --resume" in again.stderr
    other = train(
        tmp_path / "run",
        "--total-timesteps",
        400,
        "--hidden-dim",
        64,
        "--resume",
        cwd=tmp_path,
        check=False,
    )
    assert (
        other.returncode == 2
        and "--hidden-dim 32, not 64" in other.stderr
        and "Traceback" not in other.stderr
    )
    bad = train(tmp_path / "new", "--gamma", 1.5, cwd=tmp_path, check=False)
    assert bad.returncode == 2 and "--gamma 1.5" in bad.stderr and not (tmp_path / "new").exists()


def test_the_directional_reward_is_the_displacement_along_the_command():
    trainer = import_script("tools/train_ant_expert")
    env = trainer.make_ant(episode_length=50, direction_interval=10, seed=0)
    obs, _ = env.reset(seed=0)
    # body state (27) ++ unit direction
    assert obs.shape == (29,) and np.isclose(np.linalg.norm(obs[-2:]), 1.0)
    directions = [obs[-2:]]
    for _ in range(30):
        xy = env.unwrapped.data.qpos[:2].copy()
        obs, reward, *_ = env.step(env.action_space.sample())
        assert np.isclose(reward, (env.unwrapped.data.qpos[:2] - xy) @ directions[-1])
        directions.append(obs[-2:])
    # resampled every 10 steps: 3 new directions
    assert len({tuple(np.round(d, 6)) for d in directions}) == 4


def test_the_generator_writes_d4rl_ant_data_that_the_scripts_load_on_that_ant(datasets, tmp_path):
    trainer = import_script("tools/train_ant_expert")
    torch.manual_seed(0)
    expert = tmp_path / "actor.pt"
    trainer.save_actor(expert, trainer.Actor(29, 8, 16), trainer.Args(hidden_dim=16), 29, 8, 0)
    result = run_script("tools/make_maze_dataset.py", "--env", "antmaze-tiny-v0", "--dataset-id", "test/antmaze/tiny-ant-v0",
                        "--num-steps", 300, "--episode-length", 100, "--expert", expert, cwd=tmp_path)  # fmt: skip
    assert "quality:" in result.stdout and "free cells visited" in result.stdout
    task = tasks.TASKS["antmaze-tiny-v0"]
    data, data_task = tasks.load_dataset(task, tasks.make_env(task), "test/antmaze/tiny-ant-v0")
    assert data_task.ant == "d4rl" and data.observations.shape == (300, 29)
    assert np.flatnonzero(data.episode_ends).tolist() == [99, 199, 299]
    import minari

    episode = next(minari.load_dataset("test/antmaze/tiny-ant-v0").iterate_episodes())
    goals, success = episode.infos["goal"], episode.infos["success"]
    reached = np.linalg.norm(episode.observations[1:, :2] - goals[:-1], axis=-1) <= 0.5
    # success[t + 1]: action t reached the goal in force
    np.testing.assert_array_equal(success[1:], reached)
    np.testing.assert_array_equal(episode.rewards, reached.astype(float))
    missing = run_script("tools/make_maze_dataset.py", "--env", "antmaze-tiny-v0", "--expert", tmp_path / "none.pt",
                         cwd=tmp_path, check=False)  # fmt: skip
    assert missing.returncode == 2 and "train it with tools/train_ant_expert.py" in missing.stderr


def test_play_data_draws_its_goals_from_four_cells_and_diverse_data_from_all(datasets, tmp_path):
    import minari

    trainer = import_script("tools/train_ant_expert")
    torch.manual_seed(0)
    expert = tmp_path / "actor.pt"
    trainer.save_actor(expert, trainer.Actor(29, 8, 16), trainer.Args(hidden_dim=16), 29, 8, 0)
    task = dataclasses.replace(tasks.TASKS["antmaze-medium-diverse-v2"], ant="d4rl")
    cells = {}
    for goals in ("play", "diverse"):  # 30 episodes of 20 steps: each draws its first goal anew
        dataset_id = f"test/antmaze/{goals}-v0"
        run_script("tools/make_maze_dataset.py", "--env", "antmaze-medium-diverse-v2", "--goals", goals, "--expert", expert,
                   "--num-steps", 600, "--episode-length", 20, "--dataset-id", dataset_id, cwd=tmp_path)  # fmt: skip
        episode_goals = [
            e.infos["goal"][0] for e in minari.load_dataset(dataset_id).iterate_episodes()
        ]
        cells[goals] = set(zip(*tasks.maze_cell_of(task, np.array(episode_goals))))
        # goals lie in free cells
        assert all(task.maze_map[row][col] != 1 for row, col in cells[goals])
    assert len(cells["play"]) <= 4 and len(cells["diverse"]) > 8


def test_a_flip_ends_a_training_episode_as_a_failure_but_not_an_evaluation():
    trainer = import_script("tools/train_ant_expert")
    for end_when_flipped in (True, False):
        env = trainer.make_ant(
            episode_length=50, direction_interval=10, seed=0, end_when_flipped=end_when_flipped
        )
        env.reset(seed=0)
        unwrapped = env.unwrapped
        qpos = unwrapped.data.qpos.copy()
        qpos[3:7] = [0.0, 1.0, 0.0, 0.0]  # half a turn about x: on its back, at a healthy height
        unwrapped.set_state(qpos, np.zeros_like(unwrapped.data.qvel))
        _, _, terminated, _, info = env.step(np.zeros(8))
        assert info["flipped"] and not info["fell"]
        assert terminated == end_when_flipped


def test_the_expert_check_reports_the_generators_own_episodes(tmp_path):
    trainer = import_script("tools/train_ant_expert")
    torch.manual_seed(0)
    expert = tmp_path / "actor.pt"
    trainer.save_actor(expert, trainer.Actor(29, 8, 16), trainer.Args(hidden_dim=16), 29, 8, 0)
    out = tmp_path / "check.md"
    run_script(
        "tools/check_ant_expert.py", "--expert", expert, "--episodes", 1, "--out", out, cwd=tmp_path
    )
    header, _, _, _, *rows = out.read_text().splitlines()
    assert "1 episodes of 1000 steps per row" in header and "CPU min of one thread on" in header
    assert [row.split(" | ")[1] for row in rows] == ["0.0"] * 4 + ["0.2"] * 4
    # walking, then the medium, large and ultra mazes (89 free cells) at each noise
    assert [row.split(" ")[1] for row in rows] == ["walking", "medium", "large", "ultra"] * 2
    assert all("free cells visited" in row and "flipped" in row for row in rows if "maze" in row)
    assert all("/89 free cells visited" in row for row in rows if "ultra maze" in row)


def test_the_maze_task_commands_the_generators_waypoints_and_fine_tunes_a_checkpoint(tmp_path):
    trainer = import_script("tools/train_ant_expert")
    env = trainer.make_ant(episode_length=200, direction_interval=100, seed=0, maze="medium")
    obs, _ = env.reset(seed=0)
    unwrapped, planner = env.unwrapped, env.planner
    assert obs.shape == (29,) and planner.cell_of(unwrapped.data.qpos[:2]) in env.free_cells
    goals = {tuple(unwrapped.goal)}
    for _ in range(60):
        xy = unwrapped.data.qpos[:2].copy()
        towards = planner.waypoint(xy, unwrapped.goal) - xy
        # the generator's command
        np.testing.assert_allclose(obs[-2:], towards / np.linalg.norm(towards), atol=1e-5)
        np.testing.assert_allclose(
            obs[:-2], np.concatenate([unwrapped.data.qpos[2:], unwrapped.data.qvel])
        )
        obs, reward, terminated, _, info = env.step(env.action_space.sample())
        assert np.isclose(
            reward, (unwrapped.data.qpos[:2] - xy) @ (towards / np.linalg.norm(towards)), atol=1e-6
        )
        assert terminated == info["fell"]
        if info["success"]:
            assert tuple(unwrapped.goal) not in goals  # a new goal once the torso is within 0.5 m
        goals.add(tuple(unwrapped.goal))
    # put the goal under the ant: the next step reaches it
    unwrapped.goal = unwrapped.data.qpos[:2].copy()
    _, _, _, _, info = env.step(np.zeros(8))
    assert info["success"] and np.linalg.norm(unwrapped.goal - unwrapped.data.qpos[:2]) > 0.5

    train(tmp_path / "base", "--total-timesteps", 400, cwd=tmp_path)
    base = torch.load(tmp_path / "base" / "checkpoint.pt", weights_only=True)["agent"]
    tuned = train(
        tmp_path / "tuned",
        "--total-timesteps",
        300,
        "--maze",
        "medium",
        "--seed",
        1,
        "--init-from",
        tmp_path / "base" / "checkpoint.pt",
        cwd=tmp_path,
    )  # fmt: skip  (another seed: another fresh init)
    assert "fine-tuning the networks of" in tuned.stdout
    actor = torch.load(tmp_path / "tuned" / "actor.pt")
    assert "medium maze" in actor["env"]
    # it trained
    assert any(not torch.equal(actor["actor"][k], base[f"actor.{k}"]) for k in actor["actor"])
    # from there: 44 Adam steps at lr 1e-4 move a weight by well under 0.05, seed 1's own initialisation lies far off
    assert all((actor["actor"][k] - base[f"actor.{k}"]).abs().max() < 0.05 for k in actor["actor"])
    wrong = train(tmp_path / "wrong", "--hidden-dim", 64, "--init-from", tmp_path / "base" / "checkpoint.pt", cwd=tmp_path,
                  check=False)  # fmt: skip
    assert wrong.returncode == 2 and "--hidden-dim 32, not 64" in wrong.stderr
    actor_file = train(
        tmp_path / "wrong2",
        "--init-from",
        tmp_path / "tuned" / "actor.pt",
        cwd=tmp_path,
        check=False,
    )
    assert actor_file.returncode == 2 and "pass its checkpoint.pt" in actor_file.stderr
    # refused before any folder is made
    assert not (tmp_path / "wrong").exists() and not (tmp_path / "wrong2").exists()
