"""How good are pretrained HILP skills on their own? Two probes of a skills.pt, with an untrained HILP as the floor.

1. Distance: Spearman rank correlation between the Hilbert distance ||phi(s) - phi(g)|| and the maze's shortest-path
   distance (BFS over cells) for random pairs of dataset states. HILP's value is -||phi(s) - phi(g)||, so a
   representation that has learned the maze ranks far pairs far.
2. Zero-shot goal reaching: skill z = unit(phi(g) - phi(s)) at every step, on the eval env's goal (goal observation:
   its xy with zero velocity), success rate over the eval episodes. Twice: with the actor's mean clipped to [-1, 1]
   (HILP's own goal-reaching evaluation, temperature 0) and with sampled actions (what the HILP methods execute online).

    python benchmark/hilp_skill_probe.py --env pointmaze-medium-v2 \
        --dataset-id local/pointmaze/medium-planner-v0 --num-episodes 20 \
        --skill-checkpoints runs/pointmaze_cpu_skills_medium/hilp_offline/seed{1,2,3}/skills.pt
"""

import os
import sys
from collections import deque
from dataclasses import dataclass

import numpy as np
import torch
import tyro
from scipy.stats import spearmanr

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import experiment  # noqa: E402
import hilp_offline as hilp_script  # noqa: E402
import tasks  # noqa: E402


@dataclass
class Args:
    skill_checkpoints: tuple[str, ...]
    """skills.pt files made by hilp_offline.py for this maze"""
    env: str = "pointmaze-medium-v2"
    """the task whose maze and eval goal are probed (a point maze)"""
    dataset_id: str = "local/pointmaze/medium-planner-v0"
    """the dataset whose states are paired for the distance probe"""
    num_pairs: int = 5000
    """random state pairs of the distance probe"""
    num_episodes: int = 10
    """eval episodes of the zero-shot probe"""
    seed: int = 1
    """seed of the pairs, the untrained HILP and the episodes"""
    out: str = ""
    """also write the table to this markdown file"""


def cell_distances(maze_map, source):
    """Shortest-path length in cells from `source` to every free cell (BFS, 4-connected)."""
    distance, queue = {source: 0}, deque([source])
    while queue:
        row, col = queue.popleft()
        for step_row, step_col in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            cell = (row + step_row, col + step_col)
            if maze_map[cell[0]][cell[1]] != 1 and cell not in distance:
                distance[cell] = distance[(row, col)] + 1
                queue.append(cell)
    return distance


@torch.no_grad()
def distance_probe(hilp, task, observations, num_pairs, rng):
    """Spearman correlation of ||phi(s) - phi(g)|| with the BFS maze distance over random dataset pairs (s, g)."""
    pairs = rng.integers(0, len(observations), (2, num_pairs))
    rows, cols = tasks.maze_cell_of(task, observations[pairs.ravel(), :2])
    first_cells, second_cells = np.stack([rows, cols], -1).reshape(2, num_pairs, 2).tolist()
    # one BFS per source cell
    tables = {tuple(cell): cell_distances(task.maze_map, tuple(cell)) for cell in first_cells}
    maze_distance = [tables[tuple(a)][tuple(b)] for a, b in zip(first_cells, second_cells)]
    first, second = (hilp.represent(torch.as_tensor(observations[index])) for index in pairs)
    return float(spearmanr((first - second).norm(dim=-1).numpy(), maze_distance).statistic)


@torch.no_grad()
def zero_shot_probe(hilp, task, num_episodes, seed, sample):
    """Success rate of goal reaching with z = unit(phi(g) - phi(s)), acting with the mean or with samples."""
    env = tasks.make_env(task, eval_env=True)
    generator = torch.Generator().manual_seed(seed)
    goal_phi = [None]  # the episode's goal, read after its reset

    def policy(obs, step):
        if step == 0:
            goal = np.zeros_like(obs)
            goal[:2] = env.unwrapped.goal
            goal_phi[0] = hilp.represent(torch.as_tensor(goal)[None])
        obs = torch.as_tensor(obs)[None]
        skill = hilp_script.unit_skill(goal_phi[0] - hilp.represent(obs))
        action = (
            hilp.act(obs, skill, generator)
            if sample
            else hilp.actor(obs, skill)[0].clamp(-1.0, 1.0)
        )
        return action[0].numpy()

    _, _, successes = experiment.evaluate(task, env, policy, num_episodes, seed)
    env.close()
    return float(successes.mean())


def load_hilp(path, task, trained=True):
    """The HILP of a skills.pt; with trained=False, the same shapes with fresh random weights (the probes' floor)."""
    settings = torch.load(path, map_location="cpu", weights_only=True)["settings"]
    shapes = [settings[key] for key in ("obs_dim", "action_dim", "hilp_hidden_dim", "skill_dim")]
    hilp = hilp_script.HILP(*shapes)
    if trained:
        experiment.load_skills(
            path, hilp, hilp_script.SKILL_KIND, {"skill_maze": tasks.skill_maze(task)}
        )
    return hilp.eval()


def main(args):
    if args.out:
        experiment.check_writable(args.out)
    task = tasks.TASKS.get(args.env)
    if task is None or task.domain != "pointmaze":
        point_mazes = [name for name, task in tasks.TASKS.items() if task.domain == "pointmaze"]
        tasks.fail(f"--env must be a point maze, one of: {', '.join(point_mazes)}")
    env = tasks.make_env(task)
    dataset = tasks.load_dataset(task, env, args.dataset_id)[0]
    env.close()
    rows, floor = [], ("untrained", args.skill_checkpoints[0], False)
    for name, path, trained in [floor] + [(path, path, True) for path in args.skill_checkpoints]:
        torch.manual_seed(args.seed)
        hilp = load_hilp(path, task, trained)
        rho = distance_probe(
            hilp, task, dataset.observations, args.num_pairs, np.random.default_rng(args.seed)
        )
        mean, sampled = (
            zero_shot_probe(hilp, task, args.num_episodes, args.seed, sample)
            for sample in (False, True)
        )
        rows.append((name, rho, mean, sampled))
        print(
            f"{name}: distance rank correlation {rho:.3f}, zero-shot success {mean:.2f} (mean), {sampled:.2f} (sampled)"
        )
    datasets_path = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
    if os.path.isabs(datasets_path) and datasets_path.startswith(os.getcwd() + os.sep):
        datasets_path = os.path.relpath(datasets_path)
    table = [
        f"HILP skills on {args.env}: Spearman correlation of ||phi(s) - phi(g)|| with the maze distance "
        f"({args.num_pairs} dataset pairs), and zero-shot goal reaching with z = unit(phi(g) - phi(s)) "
        f"({args.num_episodes} eval episodes): acting with the actor's mean (HILP's evaluation) and with samples (the HILP "
        "methods' low level online).",
        "",
        "| skills | distance rank correlation | zero-shot success, mean action | zero-shot success, sampled action |",
        "|---|---|---|---|",
        *(
            f"| {name} | {rho:.3f} | {mean:.2f} | {sampled:.2f} |"
            for name, rho, mean, sampled in rows
        ),
        "",
        f"Command: `MINARI_DATASETS_PATH={datasets_path} python benchmark/hilp_skill_probe.py {' '.join(sys.argv[1:])}`",
    ]
    if args.out:
        with open(args.out, "w") as file:
            file.write("\n".join(table) + "\n")


if __name__ == "__main__":
    main(tyro.cli(Args))
