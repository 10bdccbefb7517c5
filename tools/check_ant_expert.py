"""Check a directional ant expert before it makes AntMaze data: how fast it walks where it is told, how often its
1000-step episodes end fallen or flipped, and how often the maze planner reaches goals with it, at the data's noise.

    python tools/check_ant_expert.py --expert assets/ant_expert.pt --out docs/benchmarks/ant_expert.md

Walking: 1000-step episodes of the free D4RL ant with a new random direction every 100 steps (the training task).
Mazes (`--mazes`: D4RL's medium and large, TAP's ultra): exactly the episodes tools/make_maze_dataset.py collects
(diverse goals): 1000 steps of the D4RL ant from a random free cell, BFS waypoints to a random goal, a new goal each
time the ant comes within 0.5 m of one. The data made with this expert should have under 10 % of episodes ending fallen
or flipped, and reach the first goal in at least 80 % of medium-maze episodes, at the dataset's noise (0.2).
"""

import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import torch
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the run module
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import make_maze_dataset as generator  # noqa: E402  (the planner, the controller and the maze tasks)
import train_ant_expert as trainer  # noqa: E402  (the directional task and its evaluation)


@dataclass
class Args:
    expert: str = "assets/ant_expert.pt"
    """the expert to check (tools/train_ant_expert.py's actor.pt, or its checkpoint.pt)"""
    episodes: int = 20
    """episodes per row of the table"""
    noise: float = 0.2
    """std of the Gaussian action noise of the noisy rows (the AntMaze datasets' level)"""
    seed: int = 0
    """seed of the episodes and the noise"""
    mazes: tuple[Literal["medium", "large", "ultra"], ...] = ("medium", "large", "ultra")
    """the mazes of the maze rows (ultra: TAP's 12 x 16 maze, 89 free cells)"""
    out: Optional[str] = None
    """write the table as markdown here (with the command that made it)"""


def walking(actor, args, noise):
    """(speed along the commanded direction in m/s, fraction fallen, fraction flipped) over --episodes episodes."""
    settings = trainer.Args(
        eval_episodes=args.episodes, episode_length=1000, direction_interval=100
    )
    return trainer.evaluate(actor, settings, noise, seed=args.seed)


def maze_quality(env_name, args, noise):
    """What --episodes 1000-step episodes of tools/make_maze_dataset.py's own collection would hold."""
    steps = args.episodes * 1000
    settings = generator.Args(
        env=env_name, num_steps=steps, action_noise=noise, expert=args.expert, seed=args.seed
    )
    return generator.collect_ant(settings, generator.TASKS[env_name], progress=False)[2]


def cpu_model():
    """The CPU as `lscpu | grep 'Model name'` names it, for the table's header."""
    try:
        with open("/proc/cpuinfo") as file:
            names = [
                line.split(":", 1)[1].strip() for line in file if line.startswith("model name")
            ]
    except OSError:
        names = []
    return names[0] if names else platform.processor() or platform.machine()


if __name__ == "__main__":
    args = tyro.cli(Args)
    if args.out:
        check_writable(args.out)
    if args.episodes < 1 or not args.noise >= 0:
        generator.fail("--episodes must be >= 1 and --noise >= 0")
    torch.set_num_threads(1)
    # CPU time, not wall time: on a shared machine it is what one free core would take
    controller, start = generator.AntController(args.expert), time.process_time()
    lines = ["| check | noise | result |", "|-|-|-|"]
    for noise in (0.0, args.noise):
        speed, fallen, flipped = walking(controller.actor, args, noise)
        walked = f"{speed:.2f} m/s; episodes ended early (torso left [0.2, 1] m) {fallen:.0%}, ever flipped {flipped:.0%}"
        lines.append(
            f"| walking along a commanded direction (new every 100 steps) | {noise} | {walked} |"
        )
        for maze in args.mazes:
            quality = maze_quality(trainer.diverse_task_name(maze), args, noise)
            lines.append(
                f"| {maze} maze, the data generator's episodes (diverse goals) | {noise} | "
                f"{generator.quality_summary(quality)} |"
            )
        print("\n".join(lines[-1 - len(args.mazes) :]), flush=True)
    table, minutes = "\n".join(lines), (time.process_time() - start) / 60
    if args.out:
        command = "python tools/check_ant_expert.py " + " ".join(sys.argv[1:])
        cost = f"{args.episodes} episodes of 1000 steps per row; {minutes:.1f} CPU min of one thread on {cpu_model()}"
        with open(args.out, "w") as file:
            file.write(f"`{command}` ({cost})\n\n{table}\n")
        print(f"wrote {args.out}")
