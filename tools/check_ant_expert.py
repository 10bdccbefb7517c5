"""Check a directional ant expert before it makes AntMaze data: how fast it walks where it is told, how often its
1000-step episodes end fallen or flipped, and how often the maze planner reaches goals with it, at the data's noise.

    python tools/check_ant_expert.py --expert assets/ant_expert.pt --out docs/benchmarks/ant_expert.md

Walking: 1000-step episodes of the free D4RL ant with a new random direction every 100 steps (the training task).
Mazes: 1000-step episodes of the D4RL ant from a random free cell to a random free cell (the start's own cell
excluded), steered as tools/make_maze_dataset.py steers it; an episode counts as reached when the ant comes within 0.5 m
of its goal. The data made with this expert should have under 10 % of episodes fallen or flipped and reach at least
80 % of medium-maze goals at the dataset's noise (0.2).
"""

import os
import sys
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch
import tyro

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
    out: Optional[str] = None
    """write the table as markdown here (with the command that made it)"""


def walking(actor, args, noise):
    """(speed along the commanded direction in m/s, fraction fallen, fraction flipped) over --episodes episodes."""
    settings = trainer.Args(eval_episodes=args.episodes, episode_length=1000, direction_interval=100)
    return trainer.evaluate(actor, settings, noise, seed=args.seed)


def maze_goal_rate(controller, env_name, args, noise):
    """The fraction of episodes whose goal is reached, and the fractions that end fallen or flipped."""
    task = generator.TASKS[env_name]
    env = generator.make_collection_env(task, 1000)
    planner = generator.WaypointPlanner(task.maze_map, scale=4.0, d4rl_frame=True)
    free_cells = [(i, j) for i, row in enumerate(task.maze_map) for j, cell in enumerate(row) if cell != 1]
    rng = np.random.default_rng(args.seed)
    reached = fallen = flipped = 0
    for episode in range(args.episodes):
        start, goal = (free_cells[k] for k in rng.choice(len(free_cells), 2, replace=False))
        env.reset(seed=args.seed + episode)
        unwrapped = env.unwrapped
        qpos = unwrapped.data.qpos.copy()
        qpos[:2] += planner.centre_of(start)
        unwrapped.set_state(qpos, unwrapped.data.qvel.copy())
        unwrapped.goal = planner.centre_of(goal) + rng.uniform(0, 1, 2) + rng.uniform(0, 0.5, 2)
        obs = np.concatenate([unwrapped.data.qpos, unwrapped.data.qvel])
        for _ in range(1000):
            action = controller.act(obs, planner.waypoint(obs[:2], unwrapped.goal))
            obs, _, _, _, info = env.step(np.clip(action + noise * rng.standard_normal(8), -1, 1))
            if info["success"]:
                reached += 1
                break
        ended_fallen, ended_flipped = generator.ant_state(env)
        fallen, flipped = fallen + ended_fallen, flipped + ended_flipped
    return reached / args.episodes, fallen / args.episodes, flipped / args.episodes


if __name__ == "__main__":
    args = tyro.cli(Args)
    if args.episodes < 1 or not args.noise >= 0:
        generator.fail("--episodes must be >= 1 and --noise >= 0")
    torch.set_num_threads(1)
    controller = generator.AntController(args.expert)
    lines = ["| check | noise | result |", "|-|-|-|"]
    for noise in (0.0, args.noise):
        speed, fallen, flipped = walking(controller.actor, args, noise)
        lines.append(f"| walking along a commanded direction (new every 100 steps) | {noise} | {speed:.2f} m/s; episodes "
                     f"ended early (torso left [0.2, 1] m) {fallen:.0%}, ever flipped {flipped:.0%} |")  # fmt: skip
        for maze in ("antmaze-medium-diverse-v2", "antmaze-large-diverse-v2"):
            rate, fallen, flipped = maze_goal_rate(controller, maze, args, noise)
            lines.append(f"| {maze.split('-')[1]} maze, random start and goal cells, BFS waypoints | {noise} | goals "
                         f"reached {rate:.0%}; episodes ending fallen {fallen:.0%}, flipped {flipped:.0%} |")  # fmt: skip
        print("\n".join(lines[-3:]), flush=True)
    table = "\n".join(lines)
    if args.out:
        command = "python tools/check_ant_expert.py " + " ".join(sys.argv[1:])
        with open(args.out, "w") as file:
            file.write(f"`{command}` ({args.episodes} episodes of 1000 steps per row)\n\n{table}\n")
        print(f"wrote {args.out}")
