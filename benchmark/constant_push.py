"""Does a constant push reach a point maze's goal? A goal that one fixed action reaches measures no exploration: an
untrained deterministic actor, whose action hardly depends on the state, may already reach it. For every task, each of
`--directions` fixed actions on the boundary of the action square [-1, 1]^2 (evenly spaced angles, scaled so the larger
component is 1) is held for a whole episode from each of `--seeds` resets; the table gives the directions that reached
the goal in at least one.

    python benchmark/constant_push.py --tasks pointmaze-medium-v2 pointmaze-medium-v2-2 pointmaze-large-v2
"""

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import numpy as np
import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
import tasks  # noqa: E402  (the task table and the env wrappers the methods use)
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)


@dataclass
class Args:
    tasks: List[str] = field(
        default_factory=lambda: ["pointmaze-medium-v2", "pointmaze-medium-v2-2"]
    )
    """point-maze tasks to test (the methods' task names)"""
    directions: int = 32
    """fixed actions per task, evenly spaced in angle"""
    seeds: int = 3
    """resets per direction (the start is jittered by the env)"""
    out: str = "docs/benchmarks/constant_push.md"
    """markdown output path"""


def push(task, action, seed):
    """The first step at which holding `action` reaches the goal, or None."""
    env = tasks.make_env(task)
    env.reset(seed=seed)
    for step in range(task.max_episode_steps):
        _, reward, terminated, truncated, _ = env.step(action)
        if reward > 0:
            return step + 1
        if terminated or truncated:
            break
    return None


def main(args):
    check_writable(args.out)
    for task_id in args.tasks:
        task = tasks.TASKS.get(task_id)
        if task is None or task.domain != "pointmaze":
            raise SystemExit(
                f"error: {task_id!r} is not a point-maze task; valid: "
                + ", ".join(name for name, t in tasks.TASKS.items() if t.domain == "pointmaze")
            )
    lines = [
        "# A constant push against the point mazes' goals",
        "",
        f"`python benchmark/constant_push.py --tasks {' '.join(args.tasks)} --directions {args.directions} "
        f"--seeds {args.seeds}`",
        "",
        f"Each of {args.directions} fixed actions (evenly spaced angles on the boundary of [-1, 1]^2) held for a whole "
        f"episode, from {args.seeds} resets each. A direction counts when at least one episode reached the goal.",
        "",
        "| task | goal cell | episode steps | directions reaching the goal | their angles (degrees) | earliest step |",
        "|-|-|-|-|-|-|",
    ]
    for task_id in args.tasks:
        task = tasks.TASKS[task_id]
        goal = next(
            (r, c)
            for r, row in enumerate(task.maze_map)
            for c, cell in enumerate(row)
            if cell == "g"
        )
        reaching, earliest = [], None
        for k in range(args.directions):
            angle = 2 * math.pi * k / args.directions
            action = np.array([math.cos(angle), math.sin(angle)], np.float32)
            action /= np.abs(action).max()
            steps = [
                s for s in (push(task, action, seed) for seed in range(args.seeds)) if s is not None
            ]
            if steps:
                reaching.append(round(math.degrees(angle)))
                earliest = min(steps) if earliest is None else min(earliest, min(steps))
        angles = ", ".join(map(str, reaching)) or "none"
        lines.append(
            f"| {task_id} | {goal} | {task.max_episode_steps} | {len(reaching)} of {args.directions} | "
            f"{angles} | {earliest if earliest is not None else '-'} |"
        )
        print(lines[-1], flush=True)
    out = REPO / args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main(tyro.cli(Args))
