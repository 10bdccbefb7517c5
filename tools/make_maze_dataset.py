"""Write a D4RL-"diverse"-like unlabeled maze dataset as a real Minari dataset, with no network and no expert.

A BFS waypoint planner over the maze cells steers a PD controller with Gaussian action noise; the goal is continuing
(a new random goal cell whenever the current one is reached, like D4RL's maze2d and Minari's pointmaze data), and
episodes have a fixed length, all ending truncated: the episode structure of D4RL's antmaze "diverse" data (1000 x
1000 steps), not Minari pointmaze's goal-to-goal segments, so skill segments and the offline buffer see the long
trajectories SUPE was built on. infos/goal holds the goal in force at each step and infos/success whether it was
reached. The planner works in cell space and hands an xy waypoint to an embodiment controller, so AntMaze needs only a
new controller (a goal-reaching ant policy), not a new planner.

    python tools/make_maze_dataset.py --env pointmaze-medium-v2 --dataset-id local/pointmaze/medium-planner-v0
    python explore_baseline.py --env pointmaze-medium-v2 --dataset-id local/pointmaze/medium-planner-v0
"""

import os
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass
from typing import Optional

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import tyro

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from explore_baseline import TASKS  # noqa: E402  (the task table: maze layouts, env ids, eval goal cells)


@dataclass
class Args:
    env: str = "pointmaze-medium-v2"
    """the task whose maze the data covers (its eval start/goal become the dataset's eval env spec)"""
    dataset_id: Optional[str] = None
    """the Minari id to write (default: local/<domain>/<maze>-planner-v0)"""
    num_steps: int = 1_000_000
    """number of transitions"""
    episode_length: int = 1000
    """fixed episode length (every episode ends truncated)"""
    action_noise: float = 0.5
    """std of the Gaussian noise added to the controller's action (before clipping to [-1, 1])"""
    kp: float = 10.0
    """proportional gain of the PD controller"""
    kd: float = 1.0
    """derivative gain of the PD controller"""
    seed: int = 0
    """seed of the episodes, goals and noise"""
    overwrite: bool = False
    """replace an existing dataset with the same id"""


def fail(message):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


class WaypointPlanner:
    """BFS over free cells: the next waypoint is the centre of the neighbouring cell closest (in steps) to the goal cell."""

    def __init__(self, maze_map, scale):
        self.free = np.array([[cell != 1 for cell in row] for row in maze_map])
        self.rows, self.cols = self.free.shape
        self.scale = scale
        self._distances = {}

    def cell_of(self, xy):
        return (
            int(np.floor((self.rows * self.scale / 2 - xy[1]) / self.scale)),
            int(np.floor((xy[0] + self.cols * self.scale / 2) / self.scale)),
        )

    def centre_of(self, cell):
        return np.array(
            [
                (cell[1] + 0.5) * self.scale - self.cols * self.scale / 2,
                self.rows * self.scale / 2 - (cell[0] + 0.5) * self.scale,
            ]
        )

    def distances_to(self, goal_cell):
        if goal_cell not in self._distances:  # cached per goal cell
            distance = np.full(self.free.shape, np.inf)
            distance[goal_cell] = 0
            queue = deque([goal_cell])
            while queue:
                i, j = queue.popleft()
                for ni, nj in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                    if self.free[ni, nj] and distance[ni, nj] == np.inf:
                        distance[ni, nj] = distance[i, j] + 1
                        queue.append((ni, nj))
            self._distances[goal_cell] = distance
        return self._distances[goal_cell]

    def waypoint(self, xy, goal_xy):
        cell, goal_cell = self.cell_of(xy), self.cell_of(goal_xy)
        if cell == goal_cell:
            return goal_xy
        distance = self.distances_to(goal_cell)
        i, j = cell
        neighbours = [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)]
        return self.centre_of(min(neighbours, key=lambda c: distance[c]))


class PointController:
    """PD control of the point mass towards a waypoint: a = kp (waypoint - xy) - kd v."""

    def __init__(self, kp, kd):
        self.kp, self.kd = kp, kd

    def act(self, obs, waypoint):
        return self.kp * (waypoint - obs["observation"][:2]) - self.kd * obs["observation"][2:4]


def make_collection_env(task, episode_length):
    """The task's maze with every free cell a possible start and goal, continuing goals, fixed episode length."""
    layout = [[1 if cell == 1 else 0 for cell in row] for row in task.maze_map]
    if task.domain != "pointmaze":
        fail(f"only point mazes have a controller so far; {task.name} needs a goal-reaching policy")
    return gym.make(task.gym_id, maze_map=layout, continuing_task=True, reset_target=True, max_episode_steps=episode_length)


def make_eval_env_spec(task):
    return gym.make(
        task.gym_id,
        maze_map=[list(row) for row in task.maze_map],
        continuing_task=False,
        max_episode_steps=task.max_episode_steps,
    ).spec


def collect(args, task):
    import minari.data_collector.episode_buffer as episode_buffer

    env = make_collection_env(task, args.episode_length)
    planner = WaypointPlanner(task.maze_map, scale=env.unwrapped.maze.maze_size_scaling)  # AntMaze: 4 m cells
    controller = PointController(args.kp, args.kd)
    rng = np.random.default_rng(args.seed)
    num_episodes = -(-args.num_steps // args.episode_length)
    episodes, start, goals_reached = [], time.time(), 0
    for index in range(num_episodes):
        steps = min(args.episode_length, args.num_steps - index * args.episode_length)
        obs, _ = env.reset(seed=args.seed * 1_000_003 + index)
        observations = {key: np.empty((steps + 1, *value.shape)) for key, value in obs.items()}
        actions = np.empty((steps, *env.action_space.shape), dtype=np.float32)
        rewards = np.empty(steps)
        # infos, T+1 rows as Minari's: goal[t] is the goal in force when action t is taken (after a switch the
        # observation's desired_goal is one step stale, P6); success[t + 1] says whether action t reached it
        infos = {"goal": np.empty((steps + 1, 2)), "success": np.zeros(steps + 1, dtype=bool)}
        for key, value in obs.items():
            observations[key][0] = value
        for t in range(steps):
            goal = infos["goal"][t] = env.unwrapped.goal.copy()
            action = controller.act(obs, planner.waypoint(obs["achieved_goal"], goal))
            actions[t] = np.clip(action + args.action_noise * rng.standard_normal(actions.shape[1:]), -1.0, 1.0)
            obs, rewards[t], _, _, _ = env.step(actions[t])
            # not info["success"]: in continuing mode the env tests it against the next goal, already switched
            infos["success"][t + 1] = np.linalg.norm(obs["achieved_goal"] - goal) <= 0.45
            goals_reached += int(not np.array_equal(env.unwrapped.goal, goal))
            for key, value in obs.items():
                observations[key][t + 1] = value
        infos["goal"][steps] = env.unwrapped.goal
        truncations = np.zeros(steps, dtype=bool)
        truncations[-1] = True
        episodes.append(
            episode_buffer.EpisodeBuffer(
                id=index,
                seed=args.seed * 1_000_003 + index,
                observations=observations,
                actions=actions,
                rewards=list(rewards),
                terminations=[False] * steps,
                truncations=list(truncations),
                infos=infos,
            )
        )
        done_steps = index * args.episode_length + steps
        if (index + 1) % max(1, num_episodes // 20) == 0 or index == num_episodes - 1:
            elapsed = time.time() - start
            print(f"{done_steps:,}/{args.num_steps:,} steps, {done_steps / elapsed:,.0f} steps/s, {goals_reached:,} goals")
    return env, episodes


if __name__ == "__main__":
    args = tyro.cli(Args)
    gym.register_envs(gymnasium_robotics)
    mazes = [name for name, task in TASKS.items() if task.maze_map is not None]
    if args.env not in mazes:
        fail(f"--env {args.env!r} is not a maze task; valid: {', '.join(mazes)}")
    for flag, value, low in [("--num-steps", args.num_steps, 1), ("--episode-length", args.episode_length, 1),
                             ("--action-noise", args.action_noise, 0), ("--seed", args.seed, 0)]:  # fmt: skip
        if not value >= low:  # NaN fails too
            fail(f"{flag} {value} must be >= {low}")
    task = TASKS[args.env]
    maze = args.env.split("-")[1]
    dataset_id = args.dataset_id or f"local/{task.domain}/{maze}-planner-v0"
    root = os.environ.get("MINARI_DATASETS_PATH", os.path.expanduser("~/.minari/datasets"))
    try:  # before minutes of collection, not after
        os.makedirs(root, exist_ok=True)
        tempfile.TemporaryFile(dir=root).close()
    except OSError as error:
        fail(f"cannot write datasets under {root} ({error.strerror}); set MINARI_DATASETS_PATH")
    make_collection_env(task, args.episode_length).close()  # refuses a maze without a controller at once
    import minari

    if dataset_id in minari.list_local_datasets():
        if not args.overwrite:
            fail(f"{dataset_id} exists under {root}; pass --overwrite to replace it")
        minari.delete_dataset(dataset_id)
    env, episodes = collect(args, task)
    dataset = minari.create_dataset_from_buffers(
        dataset_id,
        episodes,
        env=env.spec,
        eval_env=make_eval_env_spec(task),
        algorithm_name="BFS waypoint planner + PD",
        description=f"{args}",
        requirements=[f"gymnasium-robotics=={gymnasium_robotics.__version__}"],
    )
    print(f"wrote {dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps:,} steps")
