"""Fixtures: tiny Minari datasets built locally (no network, no jax), a D4RL-format file, and a script runner."""

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import gymnasium_robotics
import h5py
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task and run modules, as the scripts import them
import tasks  # noqa: E402

gym.register_envs(gymnasium_robotics)


def import_script(name):
    """Import a top-level script as a module (its main block does not run)."""
    spec = importlib.util.spec_from_file_location(name, REPO / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


explore = import_script("explore_baseline")


def collect_random_episodes(task_name, num_episodes, seed):
    """Random-action episodes in the task's maze, continuing (no goal termination), as Minari stores them."""
    import minari.data_collector.episode_buffer as episode_buffer

    task = tasks.TASKS[task_name]
    extra = {"include_cfrc_ext_in_observation": False} if task.domain == "antmaze" else {}
    env = gym.make(
        task.gym_id,
        maze_map=[list(row) for row in task.maze_map],
        continuing_task=True,
        max_episode_steps=task.max_episode_steps,
        **extra,
    )
    tasks.remove_model_file(env)
    env.action_space.seed(seed)
    episodes = []
    for index in range(num_episodes):
        obs, info = env.reset(seed=seed + index)
        observations, actions, rewards, terminations, truncations = [obs], [], [], [], []
        done = False
        while not done:
            action = env.action_space.sample()
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs), actions.append(action), rewards.append(reward)
            terminations.append(terminated), truncations.append(truncated)
            done = terminated or truncated
        stacked = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
        episodes.append(
            episode_buffer.EpisodeBuffer(
                id=index,
                seed=seed + index,
                observations=stacked,
                actions=np.stack(actions),
                rewards=rewards,
                terminations=terminations,
                truncations=truncations,
            )
        )
    return env, episodes


def make_minari_dataset(dataset_id, task_name, num_episodes, seed=0):
    import minari

    env, episodes = collect_random_episodes(task_name, num_episodes, seed)
    return minari.create_dataset_from_buffers(
        dataset_id,
        episodes,
        env=env.spec,
        eval_env=env.spec,
        algorithm_name="random",
        author="tests",
        author_email="tests@localhost",
        code_permalink="tests/conftest.py",
        description="random actions, built by the tests",
    )


@pytest.fixture(scope="session")
def datasets(tmp_path_factory):
    """Tiny Minari datasets in a temporary MINARI_DATASETS_PATH and a D4RL-format .hdf5 of the same antmaze data."""
    return build_datasets(tmp_path_factory.mktemp("minari"))


def build_datasets(root):
    Path(root).mkdir(parents=True, exist_ok=True)
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    # 2000 steps
    antmaze = make_minari_dataset("test/antmaze-tiny/random-v0", "antmaze-tiny-v0", num_episodes=20)
    # 3000 steps
    make_minari_dataset("test/pointmaze-umaze/random-v0", "pointmaze-umaze-v2", num_episodes=10)
    hdf5_path = root / "antmaze-tiny-d4rl.hdf5"
    with h5py.File(hdf5_path, "w") as file:
        columns = {
            key: [] for key in ("observations", "actions", "rewards", "terminals", "timeouts")
        }
        for episode in antmaze.iterate_episodes():
            obs = tasks.flatten_observation("antmaze", episode.observations)
            columns["observations"].append(obs[:-1]), columns["actions"].append(episode.actions)
            (
                columns["rewards"].append(episode.rewards),
                columns["terminals"].append(episode.terminations),
            )
            columns["timeouts"].append(episode.truncations)
        for key, value in columns.items():
            file.create_dataset(key, data=np.concatenate(value))
    return {
        "root": root,
        "antmaze_id": "test/antmaze-tiny/random-v0",
        "pointmaze_id": "test/pointmaze-umaze/random-v0",
        "hdf5": hdf5_path,
    }


# tiny settings shared by supe.py and online_traj_skill.py (same skills): a few offline steps, the update path reached
SKILL_TINY = ["--offline-steps", 60, "--vae-log-frequency", 20, "--vae-batch-size", 32, "--vae-hidden-dim", 16,
              "--total-timesteps", 400, "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 2,
              "--updates-per-step", 2, "--num-qs", 4, "--eval-frequency", 200, "--eval-episodes", 1,
              "--rnd-learning-starts", 150]  # fmt: skip


@pytest.fixture(scope="session")
def supe_run(datasets, tmp_path_factory):
    """A tiny supe.py run (offline skills + online) on the tiny antmaze; its folder holds skills.pt."""
    cwd = tmp_path_factory.mktemp("supe")
    run_script("supe.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *SKILL_TINY,
               "--rm-learning-starts", 150, cwd=cwd)  # fmt: skip
    return only_run(cwd)


def run_script(script, *args, cwd, check=True, timeout=600, env=None):
    """Run a script in a subprocess (cwd keeps runs/ out of the repo), with env added to its environment; print its
    output on failure."""
    Path(cwd).mkdir(parents=True, exist_ok=True)
    result = subprocess.run(
        [sys.executable, str(REPO / script), *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1", **(env or {})},
    )
    if check and result.returncode != 0:
        print(result.stdout[-5000:], result.stderr[-5000:])
        raise AssertionError(f"{script} exited with {result.returncode}")
    return result


def read_scalars(run_dir):
    """{tag: [(step, value), ...]} from the TensorBoard event files of a run (and of its pretraining/ folder)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars = {}
    for folder in (Path(run_dir), Path(run_dir) / "pretraining"):
        if folder.exists():
            accumulator = EventAccumulator(str(folder), size_guidance={"scalars": 0})
            accumulator.Reload()
            scalars.update(
                {
                    tag: [(e.step, e.value) for e in accumulator.Scalars(tag)]
                    for tag in accumulator.Tags()["scalars"]
                }
            )
    return scalars


# wall-clock measurements: the only scalars a resume may change
TIMING_TAGS = ("charts/SPS", "offline/step_time")


def resume_in_place(script, args, full_dir, cwd):
    """What the sweep runner does after a kill: resume a copy of a run from its checkpoint, in the same run folder, so the
    old and the new event files are read together. Returns the scalars of that folder without the timing tags."""
    run_dir = Path(cwd) / "runs" / Path(full_dir).name
    shutil.copytree(full_dir, run_dir)
    run_script(script, *args, "--resume", run_dir / "checkpoint.pt", cwd=cwd)
    return {tag: values for tag, values in read_scalars(run_dir).items() if tag not in TIMING_TAGS}


def check_resume_at_an_episode_end(script, args, tmp_path):
    """The skill scripts log an episode end and an evaluation at env step 200, the checkpoint's step, before the
    checkpoint is written: evaluations every 99 steps at skill steps of 4 land at 200, past the multiple 198, so the
    resumed run must also work out its next evaluation (297) itself. A run killed after the checkpoint and resumed in
    its own folder must log exactly what the uninterrupted run logged, neither dropping nor repeating anything."""
    args = [*args, "--checkpoint-frequency", 200, "--eval-frequency", 99]
    run_script(script, *args, cwd=tmp_path / "full")
    full_dir = only_run(tmp_path / "full")
    full = {tag: values for tag, values in read_scalars(full_dir).items() if tag not in TIMING_TAGS}
    assert all(
        200 in [s for s, _ in full[tag]] for tag in ("eval/success_rate", "charts/episodic_return")
    )
    assert resume_in_place(script, args, full_dir, tmp_path / "resumed") == full


def sigint_as_in_a_terminal():
    """preexec_fn of a child that a test interrupts with SIGINT: a background job of a shell script
    (`pytest ... &`, as CI may run) starts with SIGINT ignored, and every child inherits that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def only_run(cwd):
    runs = sorted((Path(cwd) / "runs").iterdir())
    assert len(runs) == 1, runs
    return runs[0]
