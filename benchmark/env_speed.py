"""Time one env step of each domain, as the scripts build it (tasks.make_env: the flat observation, episode statistics
and clipped actions), under random actions: what acting costs beside the updates.

    python benchmark/env_speed.py         # writes docs/benchmarks/env_speed.md
"""

import importlib.metadata
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task module
import tasks  # noqa: E402
from experiment import check_writable, cpu_description  # noqa: E402

# one task per domain and ant, each the default task of its family
TASK_NAMES = [
    "pointmaze-medium-v2",
    "antmaze-medium-diverse-v2",  # gymnasium-robotics' ant
    "antmaze-ultra-diverse-v0",  # the D4RL ant
    "kitchen-mixed-v0",
    "humanoidmaze-medium-navigate-singletask-v0",
    "antsoccer-arena-navigate-singletask-v0",
    "cube-single-play-singletask-v0",
    "cube-double-play-singletask-v0",
    "cube-triple-play-singletask-v0",
    "scene-play-singletask-v0",
]


@dataclass
class Args:
    rounds: int = 5
    """timed rounds per env (the median is reported)"""
    steps: int = 500
    """env steps per round (an episode that ends is reset, outside the timer)"""
    out: str = "docs/benchmarks/env_speed.md"
    """markdown output path"""


def time_steps(env, steps, rng):
    """Seconds of `steps` env steps under uniform random actions in [-1, 1]; resets are not timed."""
    env.reset(seed=int(rng.integers(2**31)))
    action_dim = env.action_space.shape[0]  # every domain's actions lie in [-1, 1]
    elapsed = 0.0
    for _ in range(steps):
        action = rng.uniform(-1, 1, action_dim).astype(np.float32)
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - start
        if terminated or truncated:
            env.reset(seed=int(rng.integers(2**31)))
    return elapsed


def main(args):
    check_writable(args.out)
    rng = np.random.default_rng(0)
    rows = []
    for name in TASK_NAMES:
        task = tasks.TASKS[name]
        env = tasks.make_env(task)
        time_steps(env, 20, rng)  # warm-up: the first steps allocate
        per_round = [time_steps(env, args.steps, rng) / args.steps for _ in range(args.rounds)]
        env.close()
        ms = statistics.median(per_round) * 1e3
        spread = f"{min(per_round) * 1e3:.2f}-{max(per_round) * 1e3:.2f}"
        obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
        rows.append(
            f"| `{name}` | {obs_dim} / {action_dim} | {ms:.2f} [{spread}] | {1e3 / ms:,.0f} |"
        )
        print(rows[-1], flush=True)
    load = " ".join(f"{value:.2f}" for value in os.getloadavg())
    libraries = ("mujoco", "gymnasium", "gymnasium-robotics", "ogbench", "numpy")
    versions = ", ".join(f"{name} {importlib.metadata.version(name)}" for name in libraries)
    lines = [
        "# One env step of each domain, random actions, one process",
        "",
        f"`python benchmark/env_speed.py --rounds {args.rounds} --steps {args.steps}`",
        "",
        f"- CPU: {cpu_description()}; load average (1, 5, 15 min) at the end: {load}",
        f"- {versions}; {os.cpu_count()} CPUs; MuJoCo steps on one thread",
        f"- {args.rounds} rounds of {args.steps} steps per env after 20 warm-up steps; resets are not timed. The env is",
        "  built by `tasks.make_env`, as the scripts build it (flat observation, episode statistics, clipped actions).",
        "",
        "| task | observation / action | ms per step, median [min-max] over rounds | steps/s |",
        "|-|-|-|-|",
        *rows,
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w") as file:
        file.write("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(tyro.cli(Args))
