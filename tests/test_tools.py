"""tools/: the maze dataset generator (determinism, episode structure, planner) and the curve/table report."""

import subprocess
import sys

import numpy as np
from conftest import REPO, explore


def make_dataset(dataset_id, seed, tmp_path):
    subprocess.run([sys.executable, str(REPO / "tools" / "make_maze_dataset.py"), "--env", "pointmaze-umaze-v2", "--num-steps",
                    "2500", "--episode-length", "1000", "--seed", str(seed), "--dataset-id", dataset_id], check=True,
                   cwd=tmp_path, capture_output=True)  # fmt: skip
    task = explore.TASKS["pointmaze-umaze-v2"]
    return explore.load_dataset(task, explore.make_env(task), dataset_id)


def test_generator_is_deterministic_with_the_official_episode_structure(datasets, tmp_path):
    import minari

    first, second = make_dataset("test/gen/a-v0", 0, tmp_path), make_dataset("test/gen/b-v0", 0, tmp_path)
    other = make_dataset("test/gen/c-v0", 1, tmp_path)
    np.testing.assert_array_equal(first.observations, second.observations)
    np.testing.assert_array_equal(first.actions, second.actions)
    assert not np.array_equal(first.observations, other.observations)
    # fixed-length episodes (the last one shorter), all truncated, none terminated, T+1 observations each
    dataset = minari.load_dataset("test/gen/a-v0")
    episodes = list(dataset.iterate_episodes())
    assert [len(e.actions) for e in episodes] == [1000, 1000, 500]
    assert all(e.truncations[-1] and not e.terminations.any() for e in episodes)
    assert all(len(e.observations["observation"]) == len(e.actions) + 1 for e in episodes)
    assert np.abs(first.actions).max() <= 1.0
    # continuing goals: the planner reaches many goals (reward 1 on arrival), and the data covers the whole maze
    assert first.rewards.sum() > 10
    cells = set(zip(*explore.maze_cell_of(explore.TASKS["pointmaze-umaze-v2"], first.observations[:, :2])))
    assert cells == {(1, 1), (1, 2), (1, 3), (2, 3), (3, 1), (3, 2), (3, 3)}
    eval_env = dataset.recover_environment(eval_env=True).unwrapped  # the task's start and goal, ending at the goal
    assert eval_env.continuing_task is False and eval_env.maze.maze_map[3][1] == "g"


def test_planner_waypoints_follow_the_maze():
    sys.path.insert(0, str(REPO / "tools"))
    import make_maze_dataset

    task = explore.TASKS["pointmaze-umaze-v2"]
    planner = make_maze_dataset.WaypointPlanner(task.maze_map, scale=1.0)
    start, goal = planner.centre_of((1, 1)), planner.centre_of((3, 1)) + 0.1
    # the U maze: from (1,1) the way to (3,1) goes right first, not through the wall below
    assert planner.cell_of(planner.waypoint(start, goal)) == (1, 2)
    assert planner.cell_of(planner.waypoint(planner.centre_of((2, 3)), goal)) == (3, 3)
    np.testing.assert_allclose(planner.waypoint(planner.centre_of((3, 1)), goal), goal)  # the final leg: the goal itself
