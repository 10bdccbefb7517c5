"""Peak memory of a short paper-config ExPLORe run with a 1M-transition AntMaze dataset and a 300k online buffer.

Builds (once) a synthetic 1000 x 1000-step Minari dataset in the antmaze-large layout (random xy inside the free cells,
random ant state: the loader and the buffers do not care what the numbers mean), runs explore_baseline.py on it for a
few hundred env steps with 20 update calls at the paper's sizes, and reports the child's peak RSS.

    python benchmark/memory.py        # writes docs/benchmarks/memory.md
"""

import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
import tasks  # noqa: E402  (the task table and its envs)

DATASET = "local/antmaze/large-synthetic-v0"


def make_synthetic_dataset(num_episodes=1000, steps=1000, seed=0):
    import minari
    import minari.data_collector.episode_buffer as episode_buffer

    task = tasks.TASKS["antmaze-large-diverse-v2"]
    env = tasks.make_env(task).unwrapped
    free = np.array(
        [
            env.maze.cell_rowcol_to_xy(np.array([i, j]))
            for i, row in enumerate(task.maze_map)
            for j, cell in enumerate(row)
            if cell != 1
        ]
    )
    rng = np.random.default_rng(seed)
    episodes = []
    for index in range(num_episodes):
        xy = free[rng.integers(len(free), size=steps + 1)] + rng.uniform(
            -1.5, 1.5, size=(steps + 1, 2)
        )
        observations = {
            "achieved_goal": xy,
            "desired_goal": np.repeat(free[:1], steps + 1, 0),
            "observation": rng.standard_normal((steps + 1, 27)),
        }
        truncations = [False] * (steps - 1) + [True]
        episodes.append(
            episode_buffer.EpisodeBuffer(
                id=index,
                observations=observations,
                actions=rng.uniform(-1, 1, (steps, 8)).astype(np.float32),
                rewards=[0.0] * steps,
                terminations=[False] * steps,
                truncations=truncations,
            )
        )
    env = gym.make(
        task.gym_id,
        maze_map=[list(r) for r in task.maze_map],
        continuing_task=True,
        include_cfrc_ext_in_observation=False,
    )
    spec = tasks.remove_model_file(env).spec
    minari.create_dataset_from_buffers(
        DATASET,
        episodes,
        env=spec,
        eval_env=spec,
        algorithm_name="synthetic",
        author="benchmark/memory.py",
        author_email="-",
        code_permalink="benchmark/memory.py",
    )


if __name__ == "__main__":
    import minari

    if sys.argv[1:]:
        print(
            f"error: benchmark/memory.py takes no flags (got {' '.join(sys.argv[1:])})",
            file=sys.stderr,
        )
        sys.exit(2)
    if DATASET not in minari.list_local_datasets():
        start = time.time()
        try:
            make_synthetic_dataset()
        except BaseException:  # an interrupted build leaves no half-made dataset behind
            shutil.rmtree(os.path.join(minari.storage.get_dataset_path(), DATASET), True)
            raise
        print(f"built {DATASET} in {time.time() - start:.0f} s")
    command = [
        sys.executable,
        str(REPO / "explore_baseline.py"),
        "--env",
        "antmaze-large-diverse-v2",
        "--dataset-id",
        DATASET,
        "--total-timesteps",
        "320",
        "--learning-starts",
        "300",
        "--buffer-size",
        "300000",
        "--eval-episodes",
        "1",
        "--exp-name",
        "memory_benchmark",
    ]
    start = time.time()
    subprocess.run(command, check=True, cwd=REPO)
    peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    buffer_mib = 300_000 * (29 + 8 + 1 + 1 + 29) * 4 / 2**20
    dataset_mib = 1_000_000 * (29 + 8 + 1 + 1 + 29) * 4 / 2**20
    report = (
        f"# Memory: 1M-transition dataset + 300k online buffer, paper-config networks\n\n"
        f"Command: `python benchmark/memory.py` (runs `{' '.join(command[1:]).replace(str(REPO) + '/', '')}`), "
        f"{time.time() - start:.0f} s.\n\n"
        f"- peak RSS of the run: **{peak_mib:,.0f} MiB** (loading the Minari episodes, flattening them, the float32 offline "
        f"buffer of {dataset_mib:,.0f} MiB, torch, the networks and 20 update calls at UTD 20)\n"
        f"- the 300k online buffer is {buffer_mib:,.0f} MiB of float32 once full; its pages are allocated lazily, so a "
        f"full run peaks at most at about {peak_mib + buffer_mib:,.0f} MiB\n"
    )
    out = REPO / "docs" / "benchmarks" / "memory.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report)
    print(report)
