"""Write a D4RL-like unlabeled maze dataset as a real Minari dataset, with no network.

A BFS waypoint planner over the maze cells steers an embodiment with Gaussian action noise. Point mazes: a PD
controller towards the waypoint. AntMaze: the D4RL ant (the paper's), steered by the directional expert of
tools/train_ant_expert.py, whose commanded direction is the unit vector to the waypoint (OGBench's recipe for its
antmaze data), at noise 0.2; the data then lies in D4RL's maze frame and the scripts run it on the D4RL ant.
The goal is continuing (a new goal cell whenever the current one is reached), episodes have a fixed length and all end
truncated: the episode structure of D4RL's antmaze data (1000 x 1000 steps), not Minari pointmaze's goal-to-goal
segments, so skill segments and the offline buffer see the long trajectories SUPE was built on. `--goals diverse` draws
every goal from all free cells and every start from all free cells (D4RL's "diverse"); `--goals play` draws goals
from a few fixed cells (D4RL's "play": hand-picked goals; here four cells drawn once from the seed). infos/goal holds
the goal in force at each step and infos/success whether it was reached. A quality summary is printed at the end.

    python tools/make_maze_dataset.py --env pointmaze-medium-v2 --dataset-id local/pointmaze/medium-planner-v0
    python tools/make_maze_dataset.py --env antmaze-medium-diverse-v2 --expert assets/ant_expert.pt
    python supe.py --env antmaze-medium-diverse-v2 --dataset-id local/antmaze/medium-diverse-d4rl-ant-v0

TAP's ultra maze (antmaze-ultra-*-v0) works the same way, with 1000-step episodes as the other mazes' data (its eval
episodes last 2000 steps); the ultra tasks read local/antmaze/ultra-diverse-d4rl-ant-v0 by default:

    python tools/make_maze_dataset.py --env antmaze-ultra-diverse-v0 --expert assets/ant_expert.pt
"""

import importlib.metadata
import os
import sys
import tempfile
import time
import warnings
from collections import deque
from dataclasses import dataclass
from typing import Literal, Optional

import gymnasium as gym
import numpy as np
import torch
import tyro

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from train_ant_expert import Actor  # noqa: E402  (the directional ant policy)

from tasks import TASKS, D4RLAntMaze, remove_model_file  # noqa: E402  (the task table, the D4RL ant)


@dataclass
class Args:
    env: str = "pointmaze-medium-v2"
    """the task whose maze the data covers (its eval start/goal become the dataset's eval env spec)"""
    dataset_id: Optional[str] = None
    """the Minari id to write (default: local/pointmaze/<maze>-planner-v0, local/antmaze/<maze>-<goals>-d4rl-ant-v0)"""
    num_steps: int = 1_000_000
    """number of transitions"""
    episode_length: int = 1000
    """fixed episode length (every episode ends truncated)"""
    action_noise: Optional[float] = None
    """std of the Gaussian noise added to the controller's action before clipping to [-1, 1] (default: 0.5 point, 0.2 ant)"""
    goals: Literal["diverse", "play"] = "diverse"
    """diverse: starts and goals from every free cell; play: goals from four fixed cells"""
    expert: str = "assets/ant_expert.pt"
    """AntMaze: the directional ant policy (tools/train_ant_expert.py's actor.pt, or its checkpoint.pt while training)"""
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

    def __init__(self, maze_map, scale, d4rl_frame=False):
        self.free = np.array([[cell != 1 for cell in row] for row in maze_map])
        self.rows, self.cols = self.free.shape
        self.scale, self.d4rl_frame = scale, d4rl_frame
        self._distances = {}

    def cell_of(self, xy):
        if self.d4rl_frame:  # cell (i, j) centred at (4j - 4, 4i - 4)
            return int(np.floor(xy[1] / self.scale + 1.5)), int(np.floor(xy[0] / self.scale + 1.5))
        return (
            int(np.floor((self.rows * self.scale / 2 - xy[1]) / self.scale)),
            int(np.floor((xy[0] + self.cols * self.scale / 2) / self.scale)),
        )

    def centre_of(self, cell):
        if self.d4rl_frame:
            return np.array([(cell[1] - 1) * self.scale, (cell[0] - 1) * self.scale])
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


class AntController:
    """The directional expert commanded towards the waypoint: its input is the ant's body state ++ unit(waypoint - xy)."""

    def __init__(self, path):
        repo_relative = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", path)
        # the committed expert, from anywhere
        path = path if os.path.isfile(path) or os.path.isabs(path) else repo_relative
        if not os.path.isfile(path):
            fail(
                f"--expert {path} does not exist: train it with tools/train_ant_expert.py (its actor.pt)"
            )
        try:
            saved = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:
            fail(f"--expert {path} is not readable ({type(error).__name__})")
        if saved.get("kind") == "ant_expert_sac":  # a checkpoint of a training in progress
            weights = {
                k[len("actor.") :]: v for k, v in saved["agent"].items() if k.startswith("actor.")
            }
            obs_dim, action_dim, hidden_dim = 29, 8, saved["args"]["hidden_dim"]
        elif saved.get("kind") == "ant_expert_actor":
            weights, obs_dim, action_dim, hidden_dim = (
                saved["actor"],
                saved["obs_dim"],
                saved["action_dim"],
                saved["hidden_dim"],
            )
        else:
            fail(f"--expert {path} was not written by tools/train_ant_expert.py")
        self.actor = Actor(obs_dim, action_dim, hidden_dim)
        self.actor.load_state_dict(weights)

    def act(self, obs, waypoint):
        direction = waypoint - obs[:2]
        return self.actor.act(
            np.concatenate([obs[2:], direction / (np.linalg.norm(direction) + 1e-6)])
        )


def ant_state(env):
    """(fallen, flipped): the torso below 0.2 m (OGBench's healthy range starts there), its up axis below the horizon."""
    data = env.unwrapped.data
    return bool(data.qpos[2] < 0.2), bool(data.xmat[1, 8] < 0)


def make_collection_env(task, episode_length):
    """The task's maze with every free cell a possible start and goal, continuing goals, fixed episode length."""
    layout = [[1 if cell == 1 else 0 for cell in row] for row in task.maze_map]
    if task.domain == "antmaze":  # the D4RL ant, whose goals the collection loop sets itself
        return gym.wrappers.TimeLimit(D4RLAntMaze(layout, continuing=True), episode_length)
    env = gym.make(
        task.gym_id,
        maze_map=layout,
        continuing_task=True,
        reset_target=True,
        max_episode_steps=episode_length,
    )
    return remove_model_file(env)


def make_eval_env_spec(task):
    env = gym.make(
        task.gym_id,
        maze_map=[list(row) for row in task.maze_map],
        continuing_task=False,
        max_episode_steps=task.max_episode_steps,
    )
    return remove_model_file(env).spec


def episode_buffer(index, seed, observations, actions, rewards, infos):
    """One Minari episode of D4RL antmaze's structure: no terminal, truncated at its last step."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    steps = len(actions)
    truncations = [False] * (steps - 1) + [True]
    return EpisodeBuffer(id=index, seed=seed, observations=observations, actions=actions, rewards=rewards,
                         terminations=[False] * steps, truncations=truncations, infos=infos)  # fmt: skip


def print_progress(args, index, num_episodes, start, goals_reached):
    """About 20 lines over the collection."""
    if (index + 1) % max(1, num_episodes // 20) == 0 or index == num_episodes - 1:
        done_steps = min((index + 1) * args.episode_length, args.num_steps)
        elapsed = time.time() - start
        print(
            f"{done_steps:,}/{args.num_steps:,} steps, {done_steps / elapsed:,.0f} steps/s, {goals_reached:,} goals"
        )


def collect(args, task):
    env = make_collection_env(task, args.episode_length)
    # AntMaze: 4 m cells
    planner = WaypointPlanner(task.maze_map, scale=env.unwrapped.maze.maze_size_scaling)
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
            actions[t] = np.clip(
                action + args.action_noise * rng.standard_normal(actions.shape[1:]), -1.0, 1.0
            )
            obs, rewards[t], _, _, _ = env.step(actions[t])
            # not info["success"]: in continuing mode the env tests it against the next goal, already switched
            infos["success"][t + 1] = np.linalg.norm(obs["achieved_goal"] - goal) <= 0.45
            goals_reached += int(not np.array_equal(env.unwrapped.goal, goal))
            for key, value in obs.items():
                observations[key][t + 1] = value
        infos["goal"][steps] = env.unwrapped.goal
        episodes.append(
            episode_buffer(
                index, args.seed * 1_000_003 + index, observations, actions, list(rewards), infos
            )
        )
        print_progress(args, index, num_episodes, start, goals_reached)
    return env, episodes


def collect_ant(args, task, progress=True):
    """D4RL-ant episodes: random start cell, goals from the goal cells, each replaced once reached (within 0.5 m)."""
    env = make_collection_env(task, args.episode_length)
    unwrapped = env.unwrapped
    planner = WaypointPlanner(task.maze_map, scale=4.0, d4rl_frame=True)
    controller = AntController(args.expert)
    rng = np.random.default_rng(args.seed)
    free_cells = [
        (i, j) for i, row in enumerate(task.maze_map) for j, cell in enumerate(row) if cell != 1
    ]
    goal_cells = (
        free_cells
        if args.goals == "diverse"
        else [free_cells[k] for k in rng.choice(len(free_cells), 4, False)]
    )

    def new_goal():  # as D4RLAntMaze: the cell centre plus U(0, 1) + U(0, 0.5) per coordinate
        cell = goal_cells[rng.integers(len(goal_cells))]
        return planner.centre_of(cell) + rng.uniform(0, 1, 2) + rng.uniform(0, 0.5, 2)

    num_episodes = -(-args.num_steps // args.episode_length)
    episodes, start, goals_reached, first_goals, fallen, flipped, visited = (
        [],
        time.time(),
        0,
        0,
        0,
        0,
        set(),
    )
    for index in range(num_episodes):
        steps = min(args.episode_length, args.num_steps - index * args.episode_length)
        goals_before = goals_reached
        env.reset(seed=args.seed * 1_000_003 + index)
        qpos = unwrapped.data.qpos.copy()  # D4RL's reset noise, moved to a random free cell
        qpos[:2] += planner.centre_of(free_cells[rng.integers(len(free_cells))])
        unwrapped.set_state(qpos, unwrapped.data.qvel.copy())
        obs, unwrapped.goal = np.concatenate([unwrapped.data.qpos, unwrapped.data.qvel]), new_goal()
        observations, actions = np.empty((steps + 1, 29)), np.empty((steps, 8), dtype=np.float32)
        infos = {"goal": np.empty((steps + 1, 2)), "success": np.zeros(steps + 1, dtype=bool)}
        observations[0] = obs
        for t in range(steps):
            goal = infos["goal"][t] = unwrapped.goal.copy()
            action = controller.act(obs, planner.waypoint(obs[:2], goal))
            actions[t] = np.clip(action + args.action_noise * rng.standard_normal(8), -1.0, 1.0)
            obs, _, _, _, info = env.step(actions[t])
            observations[t + 1], infos["success"][t + 1] = obs, info["success"]
            visited.add(planner.cell_of(obs[:2]))
            if info["success"]:
                goals_reached += 1
                unwrapped.goal = new_goal()
        infos["goal"][steps] = unwrapped.goal
        ended_fallen, ended_flipped = ant_state(env)
        fallen, flipped = fallen + ended_fallen, flipped + ended_flipped
        first_goals += goals_reached > goals_before
        episodes.append(
            episode_buffer(
                index,
                args.seed * 1_000_003 + index,
                observations,
                actions,
                list(infos["success"][1:].astype(float)),
                infos,
            )
        )
        if progress:
            print_progress(args, index, num_episodes, start, goals_reached)
    cells_visited = len(visited & set(free_cells))
    quality = dict(
        episodes=num_episodes,
        cells_visited=cells_visited,
        free_cells=len(free_cells),
        fallen=fallen,
    )
    quality.update(goals_reached=goals_reached, first_goals=first_goals, flipped=flipped)
    return env, episodes, quality


def quality_summary(quality):
    """One line: cells visited, goals reached, and how many episodes ended fallen or on the ant's back."""
    episodes = quality["episodes"]
    return (
        f"{quality['cells_visited']}/{quality['free_cells']} free cells visited, {quality['goals_reached']:,} goals reached "
        f"({quality['goals_reached'] / episodes:.1f} per episode; the first goal in {quality['first_goals'] / episodes:.0%} "
        f"of episodes), episodes ending fallen {quality['fallen'] / episodes:.1%}, flipped {quality['flipped'] / episodes:.1%}"
    )


if __name__ == "__main__":
    args = tyro.cli(Args)
    mazes = [name for name, task in TASKS.items() if task.domain in ("antmaze", "pointmaze")]
    if args.env not in mazes:
        fail(f"--env {args.env!r} is not a maze task; valid: {', '.join(mazes)}")
    for flag, value, low in [("--num-steps", args.num_steps, 1), ("--episode-length", args.episode_length, 1),
                             ("--action-noise", args.action_noise, 0), ("--seed", args.seed, 0)]:  # fmt: skip
        if value is not None and not value >= low:  # NaN fails too
            fail(f"{flag} {value} must be >= {low}")
    task = TASKS[args.env]
    maze = args.env.split("-")[1]
    if task.domain == "antmaze":
        args.action_noise = 0.2 if args.action_noise is None else args.action_noise
        dataset_id = args.dataset_id or f"local/antmaze/{maze}-{args.goals}-d4rl-ant-v0"
    else:
        args.action_noise = 0.5 if args.action_noise is None else args.action_noise
        dataset_id = args.dataset_id or f"local/{task.domain}/{maze}-planner-v0"
    root = os.path.abspath(
        os.environ.get("MINARI_DATASETS_PATH", os.path.expanduser("~/.minari/datasets"))
    )
    # minari 0.5.4 doubles a relative root when it writes the data file
    os.environ["MINARI_DATASETS_PATH"] = root
    try:  # before minutes of collection, not after
        os.makedirs(root, exist_ok=True)
        tempfile.TemporaryFile(dir=root).close()
    except OSError as error:
        fail(f"cannot write datasets under {root} ({error.strerror}); set MINARI_DATASETS_PATH")
    torch.set_num_threads(1)  # one small forward pass per step: more threads only contend
    if task.domain == "antmaze":
        # a missing or foreign expert is refused before anything is collected
        AntController(args.expert)
    import minari

    if dataset_id in minari.list_local_datasets():
        if not args.overwrite:
            fail(f"{dataset_id} exists under {root}; pass --overwrite to replace it")
        minari.delete_dataset(dataset_id)
    # the D4RL ant's env is not registered: the dataset carries its spaces instead
    if task.domain == "antmaze":
        env, episodes, quality = collect_ant(args, task)
        summary = quality_summary(quality)
        spaces = dict(observation_space=env.observation_space, action_space=env.action_space)
        algorithm = (
            f"BFS waypoint planner + directional SAC ant expert ({args.expert}), D4RL ant and frame"
        )
    else:
        env, episodes = collect(args, task)
        spaces, summary = dict(env=env.spec, eval_env=make_eval_env_spec(task)), ""
        algorithm = "BFS waypoint planner + PD"
    # the libraries the data's env comes from: the D4RL ant is OGBench's
    libraries = (
        ["gymnasium-robotics", "ogbench"] if task.domain == "antmaze" else ["gymnasium-robotics"]
    )
    requirements = [f"{name}=={importlib.metadata.version(name)}" for name in libraries]
    made_by = dict(
        author="tools/make_maze_dataset.py",
        author_email="-",
        code_permalink="tools/make_maze_dataset.py",
    )
    with warnings.catch_warnings():
        # the D4RL ant has no registered env spec to store: Minari warns that it has none
        warnings.filterwarnings("ignore", message="(`eval_env` is set to None|env_spec is None)")
        dataset = minari.create_dataset_from_buffers(
            dataset_id,
            episodes,
            algorithm_name=algorithm,
            description=f"{args}",
            requirements=requirements,
            **made_by,
            **spaces,
        )
    print(f"wrote {dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps:,} steps")
    # the scripts find it by its id under the same root (benchmark/*.sh use Minari's default too)
    print(
        f"in {os.path.join(root, dataset_id)}: the scripts read it with --dataset-id {dataset_id}"
    )
    print(f"when MINARI_DATASETS_PATH is {root} (unset means ~/.minari/datasets)")
    if summary:
        print(f"quality: {summary}")
