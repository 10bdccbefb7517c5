"""The task module (tasks.py): the task table, the envs and the datasets, with the pitfalls listed in
docs/explore_baseline.md."""

import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from conftest import REPO, run_script
from gymnasium_robotics.envs.maze import maps

import tasks  # noqa: E402  (the repository is on sys.path via conftest)


def test_task_table_has_every_documented_name():
    for maze in (
        "umaze",
        "umaze-diverse",
        "medium-play",
        "medium-diverse",
        "large-play",
        "large-diverse",
    ):
        assert f"antmaze-{maze}-v2" in tasks.TASKS
    for maze in ("medium-play", "medium-diverse", "large-play", "large-diverse"):
        for suffix in ("-2", "-3", "-4"):
            assert f"antmaze-{maze}-v2{suffix}" in tasks.TASKS
    # TAP's ultra maze has only v0 names (tests/test_d4rl_ant.py checks its maze, start and goals)
    for maze in ("ultra-play", "ultra-diverse"):
        for suffix in ("", "-2", "-3", "-4"):
            assert f"antmaze-{maze}-v0{suffix}" in tasks.TASKS
    for name in (
        "kitchen-complete-v0",
        "kitchen-partial-v0",
        "kitchen-mixed-v0",
        "pointmaze-umaze-v2",
        "pointmaze-medium-v2",
        "pointmaze-large-v2",
        "pointmaze-large-v2-3",
    ):
        assert name in tasks.TASKS
    assert tasks.TASKS["antmaze-large-diverse-v2"].dataset_id == "D4RL/antmaze/large-diverse-v1"
    # goal-agnostic data
    assert tasks.TASKS["antmaze-large-diverse-v2-3"].dataset_id == "D4RL/antmaze/large-diverse-v1"
    assert tasks.TASKS["kitchen-mixed-v0"].kitchen_tasks == (
        "microwave",
        "kettle",
        "bottom burner",
        "light switch",
    )


@pytest.mark.parametrize(
    "name, goal_cell",
    [
        ("antmaze-large-diverse-v2", (7, 9)),
        ("antmaze-large-diverse-v2-2", (7, 2)),
        ("antmaze-large-play-v2-3", (1, 10)),
        ("antmaze-large-diverse-v2-4", (7, 6)),
        ("antmaze-medium-diverse-v2", (6, 6)),
        ("antmaze-medium-play-v2-2", (1, 5)),
        ("antmaze-medium-diverse-v2-3", (6, 1)),
        ("antmaze-medium-diverse-v2-4", (6, 3)),
        ("antmaze-umaze-v2", (3, 1)),
        ("pointmaze-large-v2-3", (1, 10)),
        ("pointmaze-medium-v2", (6, 6)),
    ],
)
def test_start_and_goal_cells(name, goal_cell):
    task = tasks.TASKS[name]
    env = tasks.make_env(task)
    obs, _ = env.reset(seed=0)
    assert tuple(int(v[0]) for v in tasks.maze_cell_of(task, obs[:2])) == (1, 1)
    assert tuple(int(v[0]) for v in tasks.maze_cell_of(task, env.unwrapped.goal)) == goal_cell
    assert env.unwrapped.continuing_task is False  # the episode ends at the goal (P5)
    assert env.spec.max_episode_steps == task.max_episode_steps


def test_antmaze_observation_is_d4rl_layout():
    env = tasks.make_env(tasks.TASKS["antmaze-large-diverse-v2"])
    obs, _ = env.reset(seed=3)
    # 27-dim ant state without contact forces (P8), xy first
    assert obs.shape == (29,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[:2], env.unwrapped.data.qpos[:2], atol=1e-6)
    np.testing.assert_allclose(
        obs[2:17],
        env.unwrapped.data.qpos[2:15].tolist() + env.unwrapped.data.qvel[:2].tolist(),
        atol=1e-5,
    )


def test_cell_helper_matches_gymnasium_robotics():
    for name in ("antmaze-large-diverse-v2", "pointmaze-medium-v2"):
        task = tasks.TASKS[name]
        maze = tasks.make_env(task).unwrapped.maze
        cells = [
            (i, j) for i, row in enumerate(task.maze_map) for j, cell in enumerate(row) if cell != 1
        ]
        centres = np.array([maze.cell_rowcol_to_xy(np.array(cell)) for cell in cells])
        jitter = 0.49 * maze.maze_size_scaling * np.array([1.0, -1.0])  # still inside the same cell
        for offset in (0.0, jitter, -jitter):
            row, col = tasks.maze_cell_of(task, centres + offset)
            assert list(zip(row, col)) == cells


def test_eval_maze_is_not_mirrored_against_the_collection_maze():
    # Minari#304: a recovered eval env can be mirrored; our maps must have the free cells of the data's collection maps
    collection = {
        "large-diverse": maps.LARGE_MAZE_DIVERSE_GR,
        "large-play": maps.LARGE_MAZE,
        "medium-diverse": maps.MEDIUM_MAZE_DIVERSE_GR,
        "umaze": maps.U_MAZE,
    }
    for maze, layout in collection.items():
        ours = tasks.TASKS[f"antmaze-{maze}-v2"].maze_map
        assert [[cell == 1 for cell in row] for row in ours] == [
            [cell == 1 for cell in row] for row in layout
        ]


def test_training_reward_convention():
    assert tasks.training_reward(
        tasks.TASKS["antmaze-large-diverse-v2"], np.array([0.0, 1.0])
    ).tolist() == [-1.0, 0.0]
    assert tasks.training_reward(tasks.TASKS["pointmaze-umaze-v2"], 1.0) == 0.0
    assert tasks.training_reward(tasks.TASKS["kitchen-mixed-v0"], 3.0) == 3.0


def test_timeout_is_not_a_terminal():
    task = tasks.TASKS["antmaze-tiny-v0"]
    env = tasks.make_env(task)
    env.reset(seed=0)
    for _ in range(task.max_episode_steps):
        _, reward, terminated, truncated, info = env.step(np.zeros(8))
    assert truncated and not terminated and reward == 0.0 and not info["success"]


def test_kitchen_envs_and_observation():
    task = tasks.TASKS["kitchen-mixed-v0"]
    train_env, eval_env = tasks.make_env(task), tasks.make_env(task, eval_env=True)
    obs, _ = train_env.reset(seed=0)
    qpos = train_env.unwrapped.data.qpos  # 9 robot joints, then 21 object joints
    assert obs.shape == (30,) and len(qpos) == 30
    # robot qpos + object qpos (the env adds small observation noise)
    np.testing.assert_allclose(obs, qpos, atol=0.02)
    assert (
        not train_env.unwrapped.remove_task_when_completed
        and not train_env.unwrapped.terminate_on_tasks_completed
    )
    assert (
        eval_env.unwrapped.remove_task_when_completed
        and eval_env.unwrapped.terminate_on_tasks_completed
    )
    _, _, _, _, info = train_env.step(np.zeros(9))
    assert tasks.episode_success(task, info) is False


def check_boundaries(data, num_episodes):
    assert data.episode_ends.sum() == num_episodes and data.episode_ends[-1]
    inside = ~data.episode_ends[:-1]
    # next_observations never cross an episode, and follow on exactly inside one
    np.testing.assert_array_equal(
        data.next_observations[:-1][inside], data.observations[1:][inside]
    )
    assert (
        np.linalg.norm(
            data.next_observations[:-1][~inside] - data.observations[1:][~inside], axis=-1
        )
        > 1e-6
    ).all()


def test_minari_flattening_and_boundaries(datasets):
    task = tasks.TASKS["antmaze-tiny-v0"]
    data = tasks.load_dataset(task, tasks.make_env(task), datasets["antmaze_id"])[0]
    assert data.observations.shape == (2000, 29) and data.actions.shape == (2000, 8)
    assert np.flatnonzero(data.episode_ends).tolist() == list(range(99, 2000, 100))
    check_boundaries(data, 20)
    by_directory = tasks.load_dataset(
        task, tasks.make_env(task), dataset_path=str(datasets["root"] / datasets["antmaze_id"])
    )[0]
    np.testing.assert_array_equal(by_directory.observations, data.observations)


def test_d4rl_file_follows_qlearning_dataset(datasets, tmp_path):
    task = tasks.TASKS["antmaze-tiny-v0"]
    minari_data = tasks.load_dataset(task, tasks.make_env(task), datasets["antmaze_id"])[0]
    data = tasks.load_dataset(task, tasks.make_env(task), dataset_path=str(datasets["hdf5"]))[0]
    # d4rl.qlearning_dataset drops the step at each timeout (its next observation is the next episode's first)
    assert len(data.observations) == 2000 - 20
    check_boundaries(data, 20)
    keep = np.ones(2000, dtype=bool)
    keep[99::100] = False
    np.testing.assert_array_equal(data.observations, minari_data.observations[keep])
    np.testing.assert_array_equal(data.next_observations, minari_data.next_observations[keep])
    with h5py.File(datasets["hdf5"]) as file:
        np.savez(tmp_path / "same.npz", **{key: file[key][()] for key in file})
    from_npz = tasks.load_dataset(
        task, tasks.make_env(task), dataset_path=str(tmp_path / "same.npz")
    )[0]
    np.testing.assert_array_equal(from_npz.observations, data.observations)
    # without a `timeouts` key, qlearning_dataset's step counter (the task's episode length) finds the same boundaries
    with h5py.File(datasets["hdf5"]) as file:
        np.savez(
            tmp_path / "no_timeouts.npz",
            **{key: file[key][()] for key in file if key != "timeouts"},
        )
    counted = tasks.load_dataset(
        task, tasks.make_env(task), dataset_path=str(tmp_path / "no_timeouts.npz")
    )[0]
    np.testing.assert_array_equal(counted.observations, data.observations)
    np.testing.assert_array_equal(counted.episode_ends, data.episode_ends)


def test_unknown_env_lists_valid_names(tmp_path):
    result = run_script(
        "explore_baseline.py", "--env", "antmaze-huge-v9", cwd=tmp_path, check=False
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert (
        "unknown --env 'antmaze-huge-v9'" in result.stderr
        and "antmaze-large-diverse-v2-3" in result.stderr
        and "antmaze-ultra-play-v0-4" in result.stderr
    )
    assert len(result.stderr.strip().splitlines()) == 1
    assert "antmaze-tiny-v0" not in result.stderr  # the test corridors are not offered


def test_a_misspelt_env_gets_the_closest_name(capsys):
    with pytest.raises(SystemExit) as stop:
        tasks.resolve_task(SimpleNamespace(env_id="antmaze-larg-diverse-v2", ant=None))
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "did you mean 'antmaze-large-diverse-v2'?" in err


def test_missing_dataset_says_how_to_get_it_without_retrying(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "empty"))
    start = time.time()
    result = run_script(
        "explore_baseline.py", "--env", "antmaze-large-diverse-v2", cwd=tmp_path, check=False
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert (
        "minari download D4RL/antmaze/large-diverse-v1" in result.stderr
        and "--dataset-path" in result.stderr
    )
    assert str(tmp_path / "empty") in result.stderr
    assert time.time() - start < 25  # the downloader's retry loop would take ~23 s on its own


def test_size_mismatch_names_both_sizes(datasets, tmp_path):
    result = run_script(
        "explore_baseline.py",
        "--env",
        "antmaze-tiny-v0",
        "--dataset-id",
        datasets["pointmaze_id"],
        cwd=tmp_path,
        check=False,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    # flattened as antmaze data (achieved_goal ++ observation): 2 + 4
    assert (
        "observation size 6 and action size 2" in result.stderr and "has 29 and 8" in result.stderr
    )


def test_unreadable_and_truncated_files_are_named(datasets, tmp_path):
    garbage = tmp_path / "garbage.hdf5"
    garbage.write_bytes(b"not an hdf5 file" * 100)
    truncated = tmp_path / "truncated.hdf5"
    truncated.write_bytes(datasets["hdf5"].read_bytes()[: datasets["hdf5"].stat().st_size // 2])
    for path in (garbage, truncated):
        result = run_script(
            "explore_baseline.py",
            "--env",
            "antmaze-tiny-v0",
            "--dataset-path",
            path,
            cwd=tmp_path,
            check=False,
        )
        assert result.returncode == 2 and "Traceback" not in result.stderr
        assert f"cannot read dataset file {path}" in result.stderr


def test_every_task_builds_and_the_task_module_needs_no_torch():
    # OGBench's 72 names build 9 envs, each built once in tests/test_ogbench_tasks.py
    for name, task in tasks.TASKS.items():
        if task.domain in tasks.OGBENCH_DOMAINS:
            continue
        env = tasks.make_env(task)
        obs, _ = env.reset(seed=0)
        assert obs.shape == env.observation_space.shape and obs.dtype == np.float32, name
        obs = env.step(np.zeros(env.action_space.shape, np.float32))[0]
        assert obs.shape == env.observation_space.shape and np.isfinite(obs).all(), name
        env.close()
    code = "import sys, tasks; sys.exit('torch' in sys.modules)"
    # usable alone, without torch
    assert subprocess.run([sys.executable, "-c", code], cwd=REPO).returncode == 0


@pytest.mark.parametrize(
    "name",
    [
        "antmaze-tiny-v0",
        "pointmaze-tiny-v0",
        "antmaze-ultra-diverse-v0",
        "humanoidmaze-medium-navigate-singletask-v0",
        "antsoccer-arena-navigate-singletask-v0",
    ],
)
def test_an_env_leaves_no_model_file_behind(name, tmp_path, monkeypatch):
    # gymnasium-robotics' and OGBench's mazes write their MuJoCo model into the temporary folder,
    # one file per env, and never remove it: thousands of files after a sweep
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    env = tasks.make_env(tasks.TASKS[name])
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, np.float32))
    env.close()
    assert list(tmp_path.iterdir()) == []
