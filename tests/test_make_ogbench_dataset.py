"""tools/make_ogbench_dataset.py: Cube and Scene data from OGBench's oracles, read back by ogbench itself, unchanged."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO, sigint_as_in_a_terminal

TOOL = REPO / "tools" / "make_ogbench_dataset.py"
# 2 training episodes and 1 validation episode of 151 rows: 453 steps, a few subtasks of about 90 steps each
SMALL = ["--num-episodes", "2", "--num-val-episodes", "1", "--episode-length", "151"]
# ogbench's envs, built here: gymnasium on their float64 bounds, glfw on the missing display (nothing renders)
pytestmark = [
    pytest.mark.filterwarnings("ignore:.*precision lowered by casting"),
    pytest.mark.filterwarnings("ignore:.*DISPLAY environment variable"),
]


def run_tool(*flags):
    environment = dict(os.environ, OMP_NUM_THREADS="1")
    command = [sys.executable, str(TOOL), *flags]
    return subprocess.run(command, capture_output=True, text=True, env=environment)


def make(env_name, folder, sizes=SMALL):
    result = run_tool("--env", env_name, *sizes, "--dataset-dir", str(folder))
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


@pytest.fixture(scope="module")
def cube_single(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ogbench")
    return folder, make("cube-single-play-v0", folder)


def quality(stdout):
    """(subtasks finished, fraction of them that reached their target) from the summary line."""
    match = re.search(r"quality: (\d+) subtasks finished \(.*?\), ([\d.]+)% of them", stdout)
    return int(match[1]), float(match[2]) / 100


def test_default_folder_is_ogbenchs():
    import ogbench.utils

    sys.path.insert(0, str(REPO / "tools"))
    import make_ogbench_dataset

    assert make_ogbench_dataset.OGBENCH_DATASET_DIR == ogbench.utils.DEFAULT_DATASET_DIR


def test_cube_single_play_is_ogbenchs_format_and_ogbench_reads_it(cube_single):
    import ogbench

    folder, stdout = cube_single
    path = folder / "cube-single-play-v0.npz"
    assert sorted(os.listdir(folder)) == ["cube-single-play-v0-val.npz", "cube-single-play-v0.npz"]
    # the file as OGBench writes it: one row per step, terminals at each episode's last row, the state of each row
    with np.load(path) as file:
        raw = {key: file[key] for key in file.files}
    assert sorted(raw) == ["actions", "observations", "qpos", "qvel", "terminals"]
    assert raw["observations"].shape == (302, 28) and raw["observations"].dtype == np.float32
    assert raw["actions"].shape == (302, 5) and np.abs(raw["actions"]).max() <= 1
    assert raw["qpos"].shape == (302, 21) and raw["qvel"].shape == (302, 20)
    assert raw["terminals"].dtype == bool
    assert np.flatnonzero(raw["terminals"]).tolist() == [150, 301]
    # ogbench's own reader: the last row of each episode has no next observation, so 150 transitions per episode
    dataset = ogbench.load_dataset(str(path))
    assert dataset["observations"].shape == (300, 28) and dataset["actions"].shape == (300, 5)
    assert np.flatnonzero(dataset["terminals"]).tolist() == [149, 299]
    np.testing.assert_array_equal(dataset["next_observations"][:149], raw["observations"][1:150])
    # the default folder's lookup: make_env_and_datasets finds both files there and downloads nothing
    env, train, val = ogbench.make_env_and_datasets("cube-single-play-v0", dataset_dir=str(folder))
    assert train["observations"].shape == (300, 28) and val["observations"].shape == (150, 28)
    assert env.observation_space.shape == (28,) and env.action_space.shape == (5,)
    # qpos and qvel are the state of their row's observation: the arm's joint positions and velocities and the cube's
    # pose, which the observation reads from them (its effector pose comes from the kinematics of the step's last
    # physics substep, and its gripper contact needs a step)
    env.reset(seed=0)
    read_from_state = np.r_[0:12, 19:28]
    for row in (0, 77, 151, 301):
        qpos, qvel = raw["qpos"][row].astype(np.float64), raw["qvel"][row].astype(np.float64)
        env.unwrapped.set_state(qpos, qvel)
        observation = env.unwrapped.compute_observation()[read_from_state]
        np.testing.assert_allclose(
            observation, raw["observations"][row][read_from_state], atol=1e-5
        )
    # the single-task variant relabels rewards from qpos
    _, train, _ = ogbench.make_env_and_datasets(
        "cube-single-play-singletask-v0", dataset_path=str(path)
    )
    assert train["rewards"].shape == (300,) and train["masks"].shape == (300,)
    # the plan oracle finishes subtasks and reaches their targets
    finished, reached = quality(stdout)
    assert finished >= 3 and reached >= 0.6  # here: 3, all reached


def test_scene_play_has_button_states_and_reaches_targets(tmp_path):
    import ogbench

    # 2 + 1 episodes of 101 rows: 303 steps
    stdout = make(
        "scene-play-v0",
        tmp_path,
        ["--num-episodes", "2", "--num-val-episodes", "1", "--episode-length", "101"],
    )
    path = tmp_path / "scene-play-v0.npz"
    with np.load(path) as file:
        assert file["button_states"].shape == (202, 2) and file["button_states"].dtype == np.int64
        assert file["observations"].shape == (202, 40) and file["qpos"].shape[1] == 25
    dataset = ogbench.load_dataset(str(path), add_info=True)
    assert dataset["button_states"].shape == (200, 2) and dataset["qpos"].shape == (200, 25)
    _, train, val = ogbench.make_env_and_datasets(
        "scene-play-singletask-v0", dataset_path=str(path)
    )
    assert train["rewards"].shape == (200,) and val["observations"].shape == (100, 40)
    finished, reached = quality(stdout)
    assert finished >= 3 and reached > 0  # here: 3 (a button and 2 cubes), 2 reached
    assert "episodes redrawn (cube out of view)" in stdout


def test_an_interrupted_run_resumes_to_the_same_files(cube_single, tmp_path):
    folder, _ = cube_single
    flags = ["--env", "cube-single-play-v0", *SMALL, "--dataset-dir", str(tmp_path)]
    environment = dict(os.environ, OMP_NUM_THREADS="1")
    process = subprocess.Popen([sys.executable, str(TOOL), *flags], env=environment, preexec_fn=sigint_as_in_a_terminal,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    partial = tmp_path / "cube-single-play-v0.partial"
    deadline = time.time() + 60
    while not (partial.is_dir() and any(partial.glob("episode-*.npz"))) and time.time() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)  # after the first of 3 episodes, each a second or more
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr[-3000:]
    assert "interrupted:" in stdout and "run the same command again" in stdout
    # the episodes so far, and no file under the final names
    assert sorted(os.listdir(tmp_path)) == ["cube-single-play-v0.partial"]
    result = run_tool(*flags)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "resuming" in result.stdout and not partial.exists()
    for name in ("cube-single-play-v0.npz", "cube-single-play-v0-val.npz"):
        with np.load(folder / name) as whole, np.load(tmp_path / name) as resumed:
            assert whole.files == resumed.files
            for key in whole.files:
                np.testing.assert_array_equal(whole[key], resumed[key])


@pytest.mark.parametrize(
    "flags, message",
    [
        (
            ["--env", "cube-quadruple-play-v0"],
            "is not a dataset this tool makes; valid: cube-single-play-v0",
        ),
        (["--num-episodes", "0"], "--num-episodes 0 must be >= 1"),
        (["--episode-length", "1"], "--episode-length 1 must be >= 2"),
        (["--noise", "nan"], "--noise nan must be >= 0"),
        (["--p-random-action", "1.5"], "--p-random-action 1.5 must be <= 1"),
        (["--dataset-dir", "{folder}/a_file/data"], "cannot write under"),
        ([], "exist; pass --overwrite to replace them"),
        (["--seed", "1"], "holds a partial run with other flags: seed 0 (now 1)"),
    ],
)
def test_bad_input_is_one_line_and_exit_2_with_nothing_written(tmp_path, flags, message):
    (tmp_path / "a_file").write_text("")
    if message.startswith("exist"):
        for name in ("scene-play-v0.npz", "scene-play-v0-val.npz"):
            (tmp_path / name).write_bytes(b"")
    if message.startswith("holds"):  # a run of seed 0, interrupted
        sys.path.insert(0, str(REPO / "tools"))
        import make_ogbench_dataset as tool

        args = tool.Args(env="scene-play-v0")
        tool.settle_args(args)
        (tmp_path / "scene-play-v0.partial").mkdir()
        settings = json.dumps(tool.run_settings(args))
        (tmp_path / "scene-play-v0.partial" / "settings.json").write_text(settings)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    flags = [flag.format(folder=tmp_path) for flag in flags]
    result = run_tool("--env", "scene-play-v0", "--dataset-dir", str(tmp_path), *flags)
    assert result.returncode == 2
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1
    assert message in result.stderr
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before
