"""The tasks the methods solve: the task table (D4RL-style names and SUPE's goal variants, OGBench's
single-task ids), the envs, the offline datasets, the reward and success conventions, and the maze
geometry. No learning code and no torch, so it can be used alone:

    import tasks
    task = tasks.TASKS["antmaze-large-diverse-v2"]
    env = tasks.make_env(task)
    dataset, task = tasks.load_dataset(task, env)  # Minari's download on first use; --dataset-path files too

Docs: docs/reading_guide.md, docs/ogbench.md
"""

import contextlib
import dataclasses
import difflib
import io
import os
import socket
import sys
import tempfile
import urllib.parse
import warnings
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from typing import NamedTuple, Optional

import gymnasium as gym
import numpy as np
from ogbench.locomaze.ant import AntEnv

# gymnasium-robotics prints an unrelated Adroit notice at import
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics
    from gymnasium_robotics.envs.maze import maps

gym.register_envs(gymnasium_robotics)


@dataclass(frozen=True)
class Task:
    name: str
    domain: str  # "antmaze", "pointmaze", "kitchen" or one of OGBENCH_DOMAINS
    gym_id: Optional[str]  # None: no gymnasium-robotics env, the D4RL ant only (AntMaze ultra)
    max_episode_steps: int
    dataset_id: Optional[str] = None  # the default Minari dataset (OGBench's for its domains)
    maze_map: Optional[tuple] = None  # rows of the maze (1: wall), start cell "r" and goal cell "g"
    kitchen_tasks: tuple = ()
    # antmaze: "gymnasium" (gymnasium-robotics' ant, Minari's data) or "d4rl" (the paper's)
    ant: Optional[str] = None
    # the D4RL ant: the goal is drawn once per env as in D4RL's v0 envs (ultra), not per reset (v2)
    goal_per_env: bool = False


def _maze(rows):
    """A maze written as strings of 0 and 1 (1: wall), top row first, as a tuple of int tuples."""
    return tuple(tuple(int(cell) for cell in row) for row in rows)


# TAP's 12 x 16 maze: ULTRA_MAZE_TEST of SUPE's d4rl fork (wilcoxsonm21/d4rl) without "r" and "g"
ULTRA_MAZE = _maze(
    (
        "1111111111111111",
        "1000000010000001",
        "1011101010110101",
        "1011101000010101",
        "1000101101110101",
        "1010001000000001",
        "1000100010111011",
        "1010111010001011",
        "1000000010100001",
        "1101101000111101",
        "1101001010000001",
        "1111111111111111",
    )
)


def _with_start_and_goal(layout, goal_cell):
    rows = [list(row) for row in layout]
    rows[1][1], rows[goal_cell[0]][goal_cell[1]] = "r", "g"  # SUPE always starts in cell (1, 1)
    return tuple(tuple(row) for row in rows)


def _build_tasks():
    tasks = {}
    # goal cells of the D4RL eval maps and of SUPE's goal variants -2/-3/-4 (wilcoxsonm21/d4rl)
    goals = {
        "umaze": (maps.U_MAZE, {"": (3, 1)}),
        "medium": (maps.MEDIUM_MAZE, {"": (6, 6), "-2": (1, 5), "-3": (6, 1), "-4": (6, 3)}),
        "large": (maps.LARGE_MAZE, {"": (7, 9), "-2": (7, 2), "-3": (1, 10), "-4": (7, 6)}),
    }
    pointmaze_steps = {"umaze": 300, "medium": 600, "large": 800}
    for maze, datasets in [
        ("umaze", ["umaze", "umaze-diverse"]),
        ("medium", ["medium-play", "medium-diverse"]),
        ("large", ["large-play", "large-diverse"]),
    ]:
        layout, goal_cells = goals[maze]
        gym_maze = "UMaze" if maze == "umaze" else maze.capitalize()  # gymnasium-robotics' ids
        for suffix, cell in goal_cells.items():
            maze_map, steps = _with_start_and_goal(layout, cell), 700 if maze == "umaze" else 1000
            for name in datasets:
                task_id = f"antmaze-{name}-v2{suffix}"
                tasks[task_id] = Task(
                    task_id,
                    "antmaze",
                    f"AntMaze_{gym_maze}-v5",
                    steps,
                    f"D4RL/antmaze/{name}-v1",
                    maze_map,
                    ant="gymnasium",
                )
            task_id, steps = f"pointmaze-{maze}-v2{suffix}", pointmaze_steps[maze]
            gym_id = f"PointMaze_{gym_maze}-v3"
            tasks[task_id] = Task(
                task_id, "pointmaze", gym_id, steps, f"D4RL/pointmaze/{maze}-v2", maze_map
            )
    # ultra (TAP's antmaze-ultra-{diverse,play}-v0, SUPE's -2/-3/-4): D4RL's ant only, 2,000-step
    # episodes, the data made here by tools/make_maze_dataset.py by default (or TAP's .hdf5 files
    # through --dataset-path)
    for suffix, cell in {"": (10, 14), "-2": (1, 14), "-3": (8, 1), "-4": (8, 7)}.items():
        for name in ("ultra-diverse", "ultra-play"):
            task_id, dataset_id = f"antmaze-{name}-v0{suffix}", f"local/antmaze/{name}-d4rl-ant-v0"
            maze_map = _with_start_and_goal(ULTRA_MAZE, cell)
            tasks[task_id] = Task(
                task_id, "antmaze", None, 2000, dataset_id, maze_map, ant="d4rl", goal_per_env=True
            )
    # corridors for tests and smoke runs (no default dataset); random actions reach the goal at times
    corridor, short_corridor = (
        ((1,) * 5, (1, "r", 0, "g", 1), (1,) * 5),
        ((1,) * 4, (1, "r", "g", 1), (1,) * 4),
    )
    tasks["antmaze-tiny-v0"] = Task(
        "antmaze-tiny-v0", "antmaze", "AntMaze_UMaze-v5", 100, None, corridor, ant="gymnasium"
    )
    tasks["pointmaze-tiny-v0"] = Task(
        "pointmaze-tiny-v0", "pointmaze", "PointMaze_UMaze-v3", 100, None, short_corridor
    )
    kitchen = {
        "complete": ("microwave", "kettle", "light switch", "slide cabinet"),
        "partial": ("microwave", "kettle", "light switch", "slide cabinet"),
        "mixed": ("microwave", "kettle", "bottom burner", "light switch"),
    }
    for name, subtasks in kitchen.items():
        task_id = f"kitchen-{name}-v0"
        tasks[task_id] = Task(
            task_id, "kitchen", "FrankaKitchen-v1", 280, f"D4RL/kitchen/{name}-v2", None, subtasks
        )
    return tasks


TASKS = _build_tasks()
# per-domain settings of the SUPE README commands, shared by every method (an explicit flag always
# wins); OGBench's domains get theirs in the section at the end
DOMAIN_DEFAULTS = {
    "antmaze": dict(
        offline_relabel_type="min", num_min_qs=1, init_temperature=0.05, rm_learning_starts=10_000
    ),
    "kitchen": dict(
        offline_relabel_type="pred", num_min_qs=2, init_temperature=1.0, rm_learning_starts=5_000
    ),
}
# point mazes reuse AntMaze's algorithm settings
DOMAIN_DEFAULTS["pointmaze"] = DOMAIN_DEFAULTS["antmaze"]
# robot qpos (9) + object qpos (21): SUPE's 30-dim goal-masked observation
KITCHEN_OBS_INDICES = np.r_[0:9, 18:39]


def fail(message):
    """Print one actionable line and exit with code 2 (bad input, never a traceback)."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def resolve_task(args):
    """Look up the task and fill the per-domain defaults of the fields left at None."""
    if args.env_id not in TASKS:
        close = difflib.get_close_matches(args.env_id, TASKS, n=1)
        guess = f"did you mean {close[0]!r}? " if close else ""
        # the test corridors (no default dataset) are left out of the list
        names = [name for name, task in TASKS.items() if task.dataset_id]
        names = ", ".join(name for name in names if TASKS[name].domain not in OGBENCH_DOMAINS)
        fail(f"unknown --env {args.env_id!r}; {guess}names: {names}; and OGBench's {OGBENCH_NAMES}")
    task = TASKS[args.env_id]
    for field, value in DOMAIN_DEFAULTS[task.domain].items():
        if getattr(args, field, 0) is None:
            setattr(args, field, value)
    if args.ant is not None and task.domain != "antmaze":
        fail(f"--ant {args.ant} applies to antmaze tasks only, not to {task.name}")
    if args.ant == "gymnasium" and task.gym_id is None:
        fail(
            f"--ant gymnasium: {task.name} runs on the D4RL ant only (--ant d4rl, or leave --ant out)"
        )
    return dataclasses.replace(task, ant=args.ant) if args.ant else task


def flatten_observation(domain, obs):
    """Dict observation (one step, or stacked dataset arrays) -> the flat vector every script uses."""
    if not isinstance(obs, dict):  # the D4RL ant's observation is flat already
        return np.asarray(obs, dtype=np.float32)
    if domain == "antmaze":  # D4RL's 29-dim layout: xy first, then the 27-dim ant state
        return np.concatenate([obs["achieved_goal"], obs["observation"]], axis=-1).astype(
            np.float32
        )
    if domain == "pointmaze":  # [x, y, vx, vy]
        return np.asarray(obs["observation"], dtype=np.float32)
    return np.asarray(obs["observation"], dtype=np.float32)[..., KITCHEN_OBS_INDICES]


class D4RLAntMaze(AntEnv):
    """The ant of D4RL's AntMaze datasets and of the paper, in D4RL's maze frame: OGBench's ant, the
    D4RL ant maintained (timestep 0.02 with RK4, gear 30 on actions in [-1, 1], 5 substeps: dt 0.1;
    observation qpos ++ qvel, 29; start noise U(+-0.1)/N(0, 0.1)), in D4RL's walls. Cell (i, j) is
    centred at (4j - 4, 4i - 4), so the start cell (1, 1) is the origin. As D4RL's eval env: reward
    1 within 0.5 m of the goal, which ends the episode (unless `continuing`), the goal the "g" cell's
    centre plus U(0, 1) + U(0, 0.5) per coordinate, redrawn at every reset as in D4RL's v2 envs, or
    with `goal_per_env` drawn once as in its v0 envs (ultra)."""

    def __init__(self, maze_map, continuing=False, goal_per_env=False, render_mode=None):
        tree = ElementTree.parse(AntEnv.xml_file)
        cells = {}  # the centre of each kind of cell: 1 (a wall), "r" (start), "g" (goal)
        for i, row in enumerate(maze_map):
            for j, cell in enumerate(row):
                cells[cell] = np.array([4.0 * j - 4, 4.0 * i - 4])
                if cell == 1:  # D4RL's walls: 4 x 4 x 2 m blocks that collide with the ant
                    ElementTree.SubElement(
                        tree.find(".//worldbody"),
                        "geom",
                        type="box",
                        pos=f"{4 * j - 4} {4 * i - 4} 1",
                        size="2 2 1",
                        material="wall",
                        contype="1",
                        conaffinity="1",
                    )
        self.start_xy = cells.get("r", np.zeros(2))
        self.goal_cell_xy = cells.get("g")
        self.goal = self.goal_cell_xy
        self.continuing = continuing
        self.goal_per_env = goal_per_env
        if goal_per_env and self.goal_cell_xy is not None:
            # D4RL's v0 envs draw it in the constructor from numpy's global generator, which the
            # scripts seed before they build their envs: the training and the evaluation env each
            # keep a goal of their own, a seed repeats them, and a resumed run rebuilds the same
            # ones
            self.goal = (
                self.goal_cell_xy + np.random.uniform(0, 1, 2) + np.random.uniform(0, 0.5, 2)
            )
        # MuJoCo reads the file once, to compile the model; videos keep gymnasium's 480 x 480
        # (AntEnv's own default is 200 x 200)
        with tempfile.TemporaryDirectory() as folder:
            xml_path = os.path.join(folder, "ant_maze.xml")
            tree.write(xml_path)
            super().__init__(xml_path, render_mode=render_mode, width=480, height=480)

    # copied and pickled attribute by attribute, as a MujocoEnv: AntEnv's EzPickle would rebuild it
    # from AntEnv's own arguments (a temporary file that is gone), and redraw a goal_per_env goal
    def __getstate__(self):
        return self.__dict__.copy()

    def __setstate__(self, state):
        self.__dict__.update(state)

    def step(self, action):
        obs = super().step(action)[0]
        success = bool(np.linalg.norm(obs[:2] - self.goal) <= 0.5)
        return obs, float(success), success and not self.continuing, False, {"success": success}

    def reset_model(self):
        super().reset_model()
        self.set_xy(self.get_xy() + self.start_xy)
        if self.goal_cell_xy is not None and not self.goal_per_env:
            self.goal = self.goal_cell_xy + self.np_random.uniform(0, 1, 2)
            self.goal += self.np_random.uniform(0, 0.5, 2)
        return self.get_ob()


def make_env(task, eval_env=False, video_folder=None, video_every=1):
    """Single env with the flat observation, episode statistics and actions clipped to [-1, 1]."""
    render_mode = "rgb_array" if video_folder else None
    if task.domain == "kitchen":
        # the training env pays the number of completed subtasks at every step and never ends early
        # (SUPE's patch); the eval env pays each subtask once and terminates when all are done
        env = gym.make(
            task.gym_id,
            tasks_to_complete=list(task.kitchen_tasks),
            max_episode_steps=task.max_episode_steps,
            remove_task_when_completed=eval_env,
            terminate_on_tasks_completed=eval_env,
            render_mode=render_mode,
        )
    elif task.domain in OGBENCH_DOMAINS:
        env = ogbench_env(task, render_mode)
    elif task.ant == "d4rl":
        env = gym.wrappers.TimeLimit(
            D4RLAntMaze(task.maze_map, goal_per_env=task.goal_per_env, render_mode=render_mode),
            task.max_episode_steps,
        )
    else:
        # 27-dim ant state
        extra = {"include_cfrc_ext_in_observation": False} if task.domain == "antmaze" else {}
        env = gym.make(
            task.gym_id,
            maze_map=[list(row) for row in task.maze_map],
            continuing_task=False,
            max_episode_steps=task.max_episode_steps,
            render_mode=render_mode,
            **extra,
        )
        remove_model_file(env)
    if video_folder:  # the first episode of every evaluation round
        env = gym.wrappers.RecordVideo(
            env,
            video_folder,
            lambda episode: episode % video_every == 0,
            disable_logger=True,
        )
    flat_dim = flatten_observation(task.domain, env.observation_space.sample()).shape[-1]
    flat_space = gym.spaces.Box(-np.inf, np.inf, (flat_dim,), np.float32)
    env = gym.wrappers.TransformObservation(
        env, lambda obs: flatten_observation(task.domain, obs), flat_space
    )
    env = gym.wrappers.RecordEpisodeStatistics(env)
    return gym.wrappers.ClipAction(env)


def remove_model_file(env):
    """Delete the MuJoCo model file a maze env leaves in the temporary folder once its model is
    compiled: gymnasium-robotics' mazes and OGBench's write one per env and never remove it."""
    inner = env.unwrapped
    path = getattr(inner, "tmp_xml_file_path", None) or getattr(inner, "fullpath", "")
    if os.path.dirname(path) == tempfile.gettempdir() and os.path.isfile(path):
        with contextlib.suppress(OSError):  # Windows refuses while OGBench keeps the file open
            os.remove(path)
    return env


def training_reward(task, reward):
    """The online and offline reward convention: mazes pay -1 per step and 0 at the goal (env: 0/1),
    kitchen is raw, and so is OGBench, whose single-task envs and relabelled data pay -1/0 already
    (Cube, Scene: minus the subtasks left)."""
    return reward - 1.0 if task.domain in ("antmaze", "pointmaze") else reward


def episode_success(task, info):
    """Goal reached (mazes) or every subtask completed at some point of the episode (kitchen)."""
    if task.domain == "kitchen":
        return len(info["episode_task_completions"]) == len(task.kitchen_tasks)
    return bool(info["success"])


def skill_maze(task):
    """The maze layout without start and goal, and the ant: skills transfer across goals, never
    across mazes or ants."""
    # OGBench's env without its task: the skills serve all five tasks
    if task.domain in OGBENCH_DOMAINS:
        return task.gym_id.split("-singletask")[0]
    if not task.maze_map:
        return task.name
    layout = str(tuple(tuple(int(cell == 1) for cell in row) for row in task.maze_map))
    return layout if task.ant in (None, "gymnasium") else f"{layout} on the {task.ant} ant"


def free_cells(task):
    """The maze's free cells (row, column), the denominator of the coverage; none outside the mazes."""
    layout = task.maze_map or ()
    return [(i, j) for i, row in enumerate(layout) for j, cell in enumerate(row) if cell != 1]


def episode_seed(*keys):
    """A reset seed that depends on every key (run seed, stream, episode...): seeds 1 and 2 share no
    episodes."""
    return int(np.random.SeedSequence(list(keys)).generate_state(1)[0])


def maze_cell_of(task, xy):
    """(row, col) of the maze cell holding each xy, in the frame of the task's maze."""
    # D4RL's frame, which OGBench's mazes use too: cell (i, j) centred at (4j - 4, 4i - 4)
    if task.ant == "d4rl" or task.domain in OGBENCH_DOMAINS:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.floor(xy[:, 1] / 4 + 1.5).astype(int), np.floor(xy[:, 0] / 4 + 1.5).astype(int)
    # gymnasium-robotics' frame: centred, y up, rows down
    scale = 4.0 if task.domain == "antmaze" else 1.0
    rows, cols = len(task.maze_map), len(task.maze_map[0])
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    row = np.floor((rows * scale / 2 - xy[:, 1]) / scale).astype(int)
    col = np.floor((xy[:, 0] + cols * scale / 2) / scale).astype(int)
    return row, col


class Dataset(NamedTuple):
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray  # the episode ended in a true terminal state
    next_observations: np.ndarray
    # the last transition of an episode (next_observations[i] != observations[i + 1])
    episode_ends: np.ndarray


def _minari_dataset(dataset_id, dataset_path, maze_task=None):
    import minari

    if dataset_path is not None:
        data_dir = (
            dataset_path
            if os.path.exists(os.path.join(dataset_path, "metadata.json"))
            else os.path.join(dataset_path, "data")
        )
        if not os.path.exists(os.path.join(data_dir, "metadata.json")):
            fail(
                f"--dataset-path {dataset_path} is neither a Minari dataset directory nor an .hdf5/.npz file"
            )
        try:
            return minari.MinariDataset(data_dir)
        except Exception as error:
            fail(f"cannot read the Minari dataset at {dataset_path}: {error}")
    root = os.environ.get("MINARI_DATASETS_PATH", os.path.expanduser("~/.minari/datasets"))
    how_to = (
        f"download it on a machine with internet (`pip install 'minari[hf]'` then `minari download {dataset_id}`), "
        f"copy it under {root} (or set MINARI_DATASETS_PATH), or pass --dataset-path"
    )
    if maze_task:  # maze data can also be made on this machine
        how_to += f"; or make maze data here: python tools/make_maze_dataset.py --env {maze_task}"
    try:
        return minari.load_dataset(dataset_id)
    except FileNotFoundError:
        pass
    except Exception as error:
        fail(f"cannot read the Minari dataset {dataset_id} under {root}: {error}")
    # made on a machine by tools/make_maze_dataset.py, never downloaded
    if dataset_id.startswith("local/"):
        fail(
            f"dataset {dataset_id} is not in {root}: ids in local/ are made by tools/make_maze_dataset.py "
            f"(--dataset-id {dataset_id}); set MINARI_DATASETS_PATH to where it was written, or pass --dataset-path"
        )
    try:  # fail fast instead of letting the downloader retry for half a minute
        import huggingface_hub  # noqa: F401

        socket.create_connection(("huggingface.co", 443), timeout=5).close()
    except ImportError:
        fail(
            f"dataset {dataset_id} is not in {root} and huggingface_hub is missing, so it cannot be downloaded; {how_to}"
        )
    except OSError:
        fail(
            f"dataset {dataset_id} is not in {root} and huggingface.co cannot be reached; {how_to}"
        )
    print(f"downloading {dataset_id} into {root} (first use only)")
    try:
        return minari.load_dataset(dataset_id, download=True)
    except Exception as error:
        fail(f"downloading {dataset_id} failed ({error}); {how_to}")


def _flatten_minari(domain, dataset):
    parts = {key: [] for key in Dataset._fields}
    for episode in dataset.iterate_episodes():
        obs = flatten_observation(domain, episode.observations)
        steps = len(episode.actions)
        # Minari stores T+1 observations (v0 datasets did not: Minari#199)
        if len(obs) != steps + 1:
            fail(
                f"episode {episode.id} of {dataset.spec.dataset_id} has {len(obs)} observations for {steps} steps"
            )
        ends = np.zeros(steps, dtype=bool)
        ends[-1] = True
        for key, value in zip(
            Dataset._fields,
            (obs[:-1], episode.actions, episode.rewards, episode.terminations, obs[1:], ends),
        ):
            parts[key].append(np.asarray(value))
    return {key: np.concatenate(value) for key, value in parts.items()}


def _step_counter_timeouts(terminals, max_episode_steps):
    """d4rl.qlearning_dataset's fallback for files without `timeouts`: every max_episode_steps-th
    step of an episode."""
    timeouts, episode_step = np.zeros(len(terminals), dtype=bool), 0
    for i, terminal in enumerate(terminals):
        timeouts[i] = episode_step == max_episode_steps - 1
        episode_step = 0 if terminal or timeouts[i] else episode_step + 1
    return timeouts


def _read_d4rl_file(task, path):
    try:
        if path.endswith(".npz"):
            with np.load(path) as file:
                raw = {key: file[key] for key in file.files}
        else:
            import h5py

            with h5py.File(path, "r") as file:
                raw = {
                    key: file[key][()] for key in file.keys() if isinstance(file[key], h5py.Dataset)
                }
    except Exception as error:
        fail(f"cannot read dataset file {path}: {error}")
    if "rewards" not in raw and {"observations", "actions", "terminals", "qpos"} <= set(raw):
        # OGBench's format: `terminals` marks the last step of each trajectory; no rewards (SUPE
        # relabels them anyway)
        print(
            f"{path} is an OGBench dataset: its trajectory ends become timeouts, its missing rewards read as 0"
        )
        zeros = np.zeros(len(raw["terminals"]))
        raw = dict(
            observations=raw["observations"],
            actions=raw["actions"],
            rewards=zeros,
            terminals=zeros,
            timeouts=raw["terminals"],
        )
    missing = [key for key in ("observations", "actions", "rewards", "terminals") if key not in raw]
    if missing:
        fail(f"dataset file {path} lacks the D4RL keys {missing} (found {sorted(raw)})")
    dims = {"observations": 2, "actions": 2, "rewards": 1, "terminals": 1}
    if any(raw[key].ndim != ndim for key, ndim in dims.items()):
        shapes = ", ".join(f"{key} {raw[key].shape}" for key in dims)
        fail(
            f"dataset file {path}: observations and actions must be (steps, size), rewards and terminals (steps,); {shapes}"
        )
    per_step = [
        key
        for key in ("actions", "rewards", "terminals", "timeouts", "next_observations")
        if key in raw
    ]
    lengths = {key: len(raw[key]) for key in ["observations", *per_step]}
    if len(set(lengths.values())) > 1:
        fail(f"dataset file {path}: its per-step arrays differ in length {lengths}")
    obs = raw["observations"].astype(np.float32)
    if task.domain == "kitchen" and obs.shape[-1] == 60:
        obs = obs[:, :30]  # D4RL kitchen: drop the 30-dim goal block, as SUPE does
    if "timeouts" in raw:
        timeouts = raw["timeouts"].astype(bool)
    else:
        timeouts = _step_counter_timeouts(raw["terminals"].astype(bool), task.max_episode_steps)
    if "next_observations" in raw:
        next_obs = raw["next_observations"].astype(np.float32)[:, : obs.shape[1]]
        keep = np.ones(len(obs), dtype=bool)
    # d4rl.qlearning_dataset: pair o_t with o_t+1, drop the steps at timeouts (their o_t+1 is
    # another episode's)
    else:
        next_obs, keep = np.concatenate([obs[1:], obs[-1:]]), ~timeouts
        keep[-1] = False
    obs, next_obs = obs[keep], next_obs[keep]
    # SUPE's D4RLDataset: an episode ends wherever next_observations[i] != observations[i + 1]
    ends = np.ones(len(obs), dtype=bool)
    ends[:-1] = np.linalg.norm(obs[1:] - next_obs[:-1], axis=-1) > 1e-6
    return dict(
        observations=obs,
        actions=raw["actions"][keep],
        rewards=raw["rewards"][keep],
        terminals=raw["terminals"][keep],
        next_observations=next_obs,
        episode_ends=ends,
    )


def load_dataset(task, env, dataset_id=None, dataset_path=None, ant=None):
    """The offline data as flat float32 transitions with exact episode boundaries, checked against
    the env, and the task on the ant the data was recorded on (`ant`: the one --ant asks for)."""
    if dataset_path is not None and not os.path.exists(dataset_path):
        fail(f"--dataset-path {dataset_path} does not exist")
    if task.domain in OGBENCH_DOMAINS:
        data, source = _ogbench_dataset(task, dataset_id, dataset_path)
    elif dataset_path is not None and dataset_path.endswith((".hdf5", ".h5", ".npz")):
        data, source = _read_d4rl_file(task, dataset_path), dataset_path
    else:
        dataset_id = dataset_id or task.dataset_id
        if dataset_id is None and dataset_path is None:
            fail(f"--env {task.name} has no default dataset; pass --dataset-id or --dataset-path")
        data, source = (
            _flatten_minari(
                task.domain,
                _minari_dataset(dataset_id, dataset_path, task.name if task.maze_map else None),
            ),
            dataset_path or dataset_id,
        )
    dtypes = dict(terminals=bool, episode_ends=bool)  # the rest: float32
    data = Dataset(
        **{key: np.asarray(data[key], dtypes.get(key, np.float32)) for key in Dataset._fields}
    )
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    if data.observations.shape[1] != obs_dim or data.actions.shape[1] != action_dim:
        fail(
            f"dataset {source} has observation size {data.observations.shape[1]} and action size {data.actions.shape[1]}, "
            f"but {task.name} has {obs_dim} and {action_dim}"
        )
    if not all(
        np.isfinite(array).all()
        for array in (data.observations, data.actions, data.rewards, data.next_observations)
    ):
        fail(f"dataset {source} contains NaN or inf values")
    if task.maze_map is not None:
        task = ant_of_the_data(task, data.observations[:, :2], source, ant)
    print(
        f"offline data: {len(data.observations):,} transitions, {int(data.episode_ends.sum()):,} episodes from {source}"
    )
    return data, task


def ant_of_the_data(task, xy, source, requested=None):
    """The task on the ant whose maze frame holds the data's xy: Minari's antmaze data lies in
    gymnasium-robotics' frame (its ant); D4RL's and OGBench's files, and data made by tools/ on the
    D4RL ant, in D4RL's frame."""
    candidates = [task]
    # the other ant too (where the task has one): picked when --ant is not given, else named in the
    # refusal
    if task.domain == "antmaze" and task.gym_id is not None:
        candidates.append(
            dataclasses.replace(task, ant="gymnasium" if task.ant == "d4rl" else "d4rl")
        )
    fractions = []
    for candidate in candidates:
        row, col = maze_cell_of(candidate, xy)
        inside = (
            (row >= 0) & (row < len(task.maze_map)) & (col >= 0) & (col < len(task.maze_map[0]))
        )
        free = np.zeros(len(row), dtype=bool)
        free[inside] = np.array(task.maze_map, dtype=object)[row[inside], col[inside]] != 1
        fractions.append(free.mean())
    best = 0 if requested else int(np.argmax(fractions))
    if fractions[best] < 0.95:
        frame = f" in the {task.ant} ant's frame (--ant {requested})" if requested else ""
        if requested and len(candidates) == 2 and fractions[1] >= 0.95:
            other = candidates[1].ant
            cause = (
                f"the data lies in the {other} ant's frame ({fractions[1]:.0%} there): "
                f"pass --ant {other}, or leave --ant out"
            )
        else:
            cause = "the data belongs to another maze"
        fail(
            f"only {fractions[best]:.0%} of the xy positions in {source} lie in the free cells of {task.name}{frame}: {cause}"
        )
    if candidates[best].ant == "d4rl" and not requested:
        print(f"{source} lies in D4RL's maze frame: running the D4RL ant (as --ant d4rl would)")
    return candidates[best]


# OGBench's single-task domains (docs/ogbench.md): its ids as --env names, its envs, its datasets
# and its relabelling, all from the ogbench package. The maze domains walk OGBench's mazes (D4RL's
# medium and large, its own giant, an arena).
OGBENCH_DOMAINS = ("humanoidmaze", "antsoccer", "cube", "scene")
OGBENCH_NAMES = (
    "humanoidmaze-{medium,large,giant}-{navigate,stitch}, antsoccer-{arena,medium}-navigate, "
    "cube-{single,double,triple}-play and scene-play, each as <name>-singletask[-task{1..5}]-v0"
)
# ogbench/locomaze/maze.py's giant maze, rows top to bottom (1: wall)
GIANT_MAZE = _maze(
    (
        "1111111111111111",
        "1010000001100001",
        "1010110101001101",
        "1000100100010001",
        "1011101111110101",
        "1000100010000101",
        "1110101001010111",
        "1000100100010001",
        "1010101111110101",
        "1011100010001101",
        "1000001000100001",
        "1111111111111111",
    )
)
# navigation pays -1/0 and ends at the goal like AntMaze; manipulation counts subtasks like Kitchen
DOMAIN_DEFAULTS["humanoidmaze"] = DOMAIN_DEFAULTS["antsoccer"] = DOMAIN_DEFAULTS["antmaze"]
DOMAIN_DEFAULTS["cube"] = DOMAIN_DEFAULTS["scene"] = DOMAIN_DEFAULTS["kitchen"]


def _ogbench_tasks():
    walled_room = tuple((1,) * 8 if i in (0, 7) else (1,) + (0,) * 6 + (1,) for i in range(8))
    mazes = {
        "medium": maps.MEDIUM_MAZE,
        "large": maps.LARGE_MAZE,
        "giant": GIANT_MAZE,
        "arena": walled_room,
    }
    # OGBench's dataset name (without -v0) -> its env's episode length and the maze its agent walks
    datasets = {
        f"humanoidmaze-{maze}-{kind}": (4000 if maze == "giant" else 2000, maze)
        for maze in ("medium", "large", "giant")
        for kind in ("navigate", "stitch")
    }
    datasets["antsoccer-arena-navigate"] = (1000, "arena")
    datasets["antsoccer-medium-navigate"] = (1000, "medium")
    for objects, steps in [("single", 200), ("double", 500), ("triple", 1000)]:
        datasets[f"cube-{objects}-play"] = (steps, None)
    # OGBench's 750 steps are no whole number of 4-step skills, which the skill scripts need: 188
    # skills
    datasets["scene-play"] = (752, None)
    tasks = {}
    for dataset, (steps, maze) in datasets.items():
        layout = tuple(tuple(row) for row in mazes[maze]) if maze else None
        env_name = dataset.rsplit("-", 1)[0]  # OGBench's env: the dataset's name without its kind
        # no suffix: OGBench's default task
        for suffix in ["", "-task1", "-task2", "-task3", "-task4", "-task5"]:
            name = f"{dataset}-singletask{suffix}-v0"
            gym_id = f"{env_name}-singletask{suffix}-v0"
            tasks[name] = Task(name, dataset.split("-")[0], gym_id, steps, f"{dataset}-v0", layout)
    return tasks


TASKS.update(_ogbench_tasks())


def ogbench_env(task, render_mode=None):
    """OGBench's single-task env from ogbench.make_env_and_datasets(name, env_only=True), with the
    task's time limit."""
    import ogbench

    extra = {"render_mode": render_mode} if render_mode else {}
    # the manipulation envs build their action space anew at every use, with a warning about its
    # float64 bounds
    warnings.filterwarnings("ignore", message=".*precision lowered by casting to float32")
    env = ogbench.make_env_and_datasets(
        task.name, env_only=True, max_episode_steps=task.max_episode_steps, **extra
    )
    return remove_model_file(env)


def _ogbench_dataset(task, dataset_id, dataset_path):
    """OGBench's loader and single-task relabelling (rewards and masks computed from the stored qpos
    and button states, as make_env_and_datasets does, with an env of the task's own); the -val.npz
    file beside it is not read: no method here validates."""
    import ogbench
    from ogbench.relabel_utils import relabel_dataset

    path = dataset_path or _ogbench_download(dataset_id or task.dataset_id)
    if not path.endswith(".npz"):
        fail(
            f"--dataset-path {path}: {task.name} reads OGBench's .npz files (as ogbench.download_datasets writes)"
        )
    needed = ["observations", "actions", "terminals", "qpos"]
    needed += ["button_states"] if task.domain == "scene" else []
    try:
        with np.load(path) as file:
            found = sorted(file.files)
    except Exception as error:
        fail(f"cannot read dataset file {path}: {error}")
    missing = [key for key in needed if key not in found]
    if missing:
        fail(
            f"dataset file {path} lacks {missing}, which OGBench computes {task.name}'s rewards from (found {found})"
        )
    relabel_env = ogbench_env(task)
    # the maze envs' reset, which sets the goal, draws from numpy's global generator: leave it as it
    # was
    numpy_state = np.random.get_state()
    try:
        data = ogbench.load_dataset(path, add_info=True)
        relabel_dataset(task.gym_id, relabel_env, data)
    except Exception as error:
        fail(f"cannot read OGBench dataset file {path} for {task.name}: {error}")
    np.random.set_state(numpy_state)
    # OGBench's masks are 0 where the task is done: a true terminal; its terminals mark the
    # trajectories' last steps
    return dict(
        observations=data["observations"],
        actions=data["actions"],
        rewards=data["rewards"],
        terminals=data["masks"] == 0,
        next_observations=data["next_observations"],
        episode_ends=data["terminals"] == 1,
    ), path


def _ogbench_download(dataset_id):
    """The path of OGBench's dataset file in its default folder, downloaded by OGBench's downloader
    on first use."""
    from ogbench.utils import DATASET_URL, DEFAULT_DATASET_DIR, download_datasets

    folder = os.path.expanduser(DEFAULT_DATASET_DIR)
    path = os.path.join(folder, f"{dataset_id}.npz")
    if os.path.exists(path):
        return path
    how_to = (
        f"download it on a machine with internet (python -c \"import ogbench; ogbench.download_datasets(['{dataset_id}'])\") "
        f"and copy {dataset_id}.npz into {folder}, or pass --dataset-path /path/to/{dataset_id}.npz"
    )
    host = urllib.parse.urlparse(DATASET_URL).hostname
    try:  # fail fast, and before the downloader creates anything
        socket.create_connection((host, 443), timeout=5).close()
    except OSError:
        fail(
            f"OGBench dataset {dataset_id} is not in {folder} and {host} cannot be reached; {how_to}"
        )
    print(f"downloading {dataset_id} into {folder} (first use only)")
    new_folders = [d for d in (os.path.dirname(folder), folder) if not os.path.isdir(d)]
    try:
        download_datasets([dataset_id], folder)
    except Exception as error:  # a failed download leaves nothing behind
        for leftover in (f"{path}.tmp", path.replace(".npz", "-val.npz.tmp")):
            if os.path.exists(leftover):
                os.remove(leftover)
        for new_folder in reversed(new_folders):
            if not os.listdir(new_folder):
                os.rmdir(new_folder)
        fail(f"downloading OGBench dataset {dataset_id} failed ({error}); {how_to}")
    return path
