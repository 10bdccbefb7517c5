"""OGBench's single-task domains (HumanoidMaze, AntSoccer, Cube, Scene) by name: the task table, the envs, OGBench's
dataset format read and relabelled by OGBench's own code, the refusal without data, and a few steps of every script on
every domain. The datasets are made here by stepping OGBench's envs with random actions (docs/ogbench.md)."""

import types

import gymnasium as gym
import numpy as np
import ogbench
import pytest
from conftest import only_run, read_scalars, run_script

import tasks  # noqa: E402  (the repository is on sys.path via conftest)

# one task per domain for the script runs: the cheapest episodes (the scripts evaluate at step 0 and at the end)
RUN_TASKS = {
    "humanoidmaze": "humanoidmaze-medium-navigate-singletask-task2-v0",
    "antsoccer": "antsoccer-arena-navigate-singletask-v0",
    "cube": "cube-single-play-singletask-task1-v0",
    "scene": "scene-play-singletask-v0",
}
# OGBench's env ids -> observation size, action size, episode length (OGBench's registration)
ENVS = {
    "humanoidmaze-medium-singletask-v0": (69, 21, 2000),
    "humanoidmaze-large-singletask-v0": (69, 21, 2000),
    "humanoidmaze-giant-singletask-v0": (69, 21, 4000),
    "antsoccer-arena-singletask-v0": (42, 8, 1000),
    "antsoccer-medium-singletask-v0": (42, 8, 1000),
    "cube-single-singletask-v0": (28, 5, 200),
    "cube-double-singletask-v0": (37, 5, 500),
    "cube-triple-singletask-v0": (46, 5, 1000),
    "scene-singletask-v0": (40, 5, 750),
}
COMMON = ["--total-timesteps", 104, "--learning-starts", 80, "--batch-size", 8, "--hidden-dim", 8,
          "--utd-ratio", 1, "--num-qs", 2, "--eval-frequency", 1000, "--eval-episodes", 1,
          "--checkpoint-frequency", 0, "--compile", "no", "--rnd-learning-starts", 88]  # fmt: skip
SKILLS = ["--offline-steps", 4, "--vae-batch-size", 8, "--vae-hidden-dim", 8, "--vae-log-frequency", 2,
          "--updates-per-step", 1]  # fmt: skip
SCRIPTS = {
    "explore_baseline.py": [*COMMON, "--rm-learning-starts", 88],
    "supe.py": [*COMMON, *SKILLS, "--rm-learning-starts", 88],
    "online_traj_skill.py": [*COMMON, *SKILLS],
    "hilp_offline.py": [*COMMON, "--offline-steps", 4, "--hilp-batch-size", 8, "--hilp-hidden-dim", 8,
                        "--hilp-log-frequency", 2, "--updates-per-step", 1, "--rm-learning-starts", 88],
}  # fmt: skip


def collect_ogbench_dataset(path, task, num_trajectories, steps, seed, at_goal=()):
    """Random-action trajectories stored as OGBench's data generators store them: in the goal-conditioned env of the
    task's dataset, per step the observation before it, the action, `terminals` 1 at a trajectory's last step, and the
    qpos, qvel (and Scene's button states) before it, from the step's info; <path>-val.npz holds one more trajectory.
    The steps of the first trajectory listed in `at_goal` start with the agent put on the task's goal, and the step after
    them back at its start (mazes only)."""
    env = ogbench.make_env_and_datasets(task.dataset_id, env_only=True, terminate_at_goal=False)
    tasks.remove_model_file(env)
    if at_goal:  # the goal the single-task env sets at its reset, which OGBench's relabelling reads
        single_task = tasks.ogbench_env(task)
        single_task.reset(seed=0)
        goal_xy = single_task.unwrapped.cur_goal_xy
        placed = {**{step: goal_xy for step in at_goal}, max(at_goal) + 1: None}
    columns = {key: [] for key in ("observations", "actions", "terminals", "qpos", "qvel")}
    if task.domain == "scene":
        columns["button_states"] = []
    env.action_space.seed(seed)
    for trajectory in range(num_trajectories + 1):
        obs, _ = env.reset(seed=seed + trajectory)
        start_xy = env.unwrapped.get_xy() if at_goal else None
        for step in range(steps):
            if trajectory == 0 and step in (placed if at_goal else ()):
                env.unwrapped.set_xy(start_xy if placed[step] is None else placed[step])
                obs = env.unwrapped.get_ob()
            action = env.action_space.sample()
            next_obs, _, _, _, info = env.step(action)
            columns["observations"].append(obs), columns["actions"].append(action)
            columns["terminals"].append(step == steps - 1)
            columns["qpos"].append(info["prev_qpos"]), columns["qvel"].append(info["prev_qvel"])
            if "button_states" in columns:
                columns["button_states"].append(info["prev_button_states"])
            obs = next_obs
    split = num_trajectories * steps
    for file, rows in (
        (path, slice(0, split)),
        (str(path).replace(".npz", "-val.npz"), slice(split, None)),
    ):
        np.savez_compressed(file, **{key: np.array(value[rows], dtype=bool if key == "terminals" else
                                                   np.int64 if key == "button_states" else np.float32)
                                     for key, value in columns.items()})  # fmt: skip
    return path


@pytest.fixture(scope="module")
def ogbench_files(tmp_path_factory):
    """A small OGBench-format dataset per domain: 2 trajectories of 60 steps (and one in the -val file)."""
    folder = tmp_path_factory.mktemp("ogbench")
    return {
        domain: collect_ogbench_dataset(
            folder / f"{tasks.TASKS[name].dataset_id}.npz", tasks.TASKS[name], 2, 60, seed=0,
            at_goal=range(20, 30) if domain == "humanoidmaze" else (),
        )
        for domain, name in RUN_TASKS.items()
    }  # fmt: skip


def test_every_name_is_in_the_table_with_ogbench_s_env_and_dataset():
    families = [
        f"humanoidmaze-{maze}-{kind}"
        for maze in ("medium", "large", "giant")
        for kind in ("navigate", "stitch")
    ]
    families += ["antsoccer-arena-navigate", "antsoccer-medium-navigate", "cube-single-play", "cube-double-play",
                 "cube-triple-play", "scene-play"]  # fmt: skip
    names = [f"{family}-singletask{suffix}-v0" for family in families
             for suffix in ("", "-task1", "-task2", "-task3", "-task4", "-task5")]  # fmt: skip
    assert sorted(names) == sorted(
        n for n, t in tasks.TASKS.items() if t.domain in tasks.OGBENCH_DOMAINS
    )
    for name in names:
        task = tasks.TASKS[name]
        # what make_env_and_datasets derives from the name: the env without the dataset's kind, the dataset without the task
        kind = next(k for k in ("-navigate", "-stitch", "-play") if k in name)
        assert task.gym_id == name.replace(kind, "")
        assert task.dataset_id == name.split("-singletask")[0] + "-v0"
        registered = gym.spec(task.gym_id).max_episode_steps
        assert task.max_episode_steps == (752 if task.domain == "scene" else registered), name
        assert task.max_episode_steps % 4 == 0  # whole 4-step skills per episode
        assert (task.maze_map is not None) == (task.domain in ("humanoidmaze", "antsoccer"))


@pytest.mark.parametrize("gym_id", ENVS)
def test_every_env_builds_with_ogbench_s_sizes_and_episode_length(gym_id):
    task = next(t for t in tasks.TASKS.values() if t.gym_id == gym_id)
    obs_dim, action_dim, steps = ENVS[gym_id]
    env = tasks.make_env(task)
    obs, _ = env.reset(seed=0)
    assert (
        obs.shape == (obs_dim,)
        and obs.dtype == np.float32
        and env.action_space.shape == (action_dim,)
    )
    assert gym.spec(gym_id).max_episode_steps == steps
    limit = env
    while not isinstance(limit, gym.wrappers.TimeLimit):
        limit = limit.env
    assert limit._max_episode_steps == task.max_episode_steps
    obs, reward, terminated, truncated, info = env.step(np.zeros(action_dim, np.float32))
    assert np.isfinite(obs).all() and not terminated and not tasks.episode_success(task, info)
    # -1 per unsatisfied subtask (one for the mazes), as OGBench's single-task env pays
    assert reward < 0 and tasks.training_reward(task, reward) == reward


def test_an_episode_is_truncated_at_its_length():
    task = tasks.TASKS["cube-single-play-singletask-task3-v0"]
    env = tasks.make_env(task)
    env.reset(seed=0)
    for step in range(1, task.max_episode_steps + 1):
        *_, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated and truncated == (step == task.max_episode_steps)
    assert info["episode"]["l"] == 200 and info["episode"]["r"] == -200


MAZES = [
    "humanoidmaze-medium",
    "humanoidmaze-large",
    "humanoidmaze-giant",
    "antsoccer-arena",
    "antsoccer-medium",
]


@pytest.mark.parametrize("maze", MAZES)
def test_the_mazes_and_their_cells_are_ogbench_s(maze):
    task = tasks.TASKS[f"{maze}-navigate-singletask-v0"]
    env = tasks.ogbench_env(task).unwrapped
    np.testing.assert_array_equal(np.array(task.maze_map), env.maze_map)
    # points all over each free cell land in the cell OGBench's env says
    free = np.argwhere(env.maze_map == 0)
    jitter = np.random.default_rng(0).uniform(-1.9, 1.9, (len(free), 2))
    xy = np.array([env.ij_to_xy(cell) for cell in free]) + jitter
    rows, cols = tasks.maze_cell_of(task, xy)
    assert list(zip(rows.tolist(), cols.tolist())) == [env.xy_to_ij(point) for point in xy]


def test_skills_serve_the_five_tasks_of_one_env_only():
    names = ["humanoidmaze-large-navigate-singletask-task1-v0", "humanoidmaze-large-stitch-singletask-v0",
             "humanoidmaze-medium-navigate-singletask-task1-v0", "antsoccer-medium-navigate-singletask-task1-v0",
             "cube-double-play-singletask-task1-v0", "cube-double-play-singletask-task5-v0",
             "cube-triple-play-singletask-v0"]  # fmt: skip
    keys = [tasks.skill_maze(tasks.TASKS[name]) for name in names]
    expected = ["humanoidmaze-large", "humanoidmaze-large", "humanoidmaze-medium", "antsoccer-medium",
                "cube-double", "cube-double", "cube-triple"]  # fmt: skip
    assert keys == expected


@pytest.mark.parametrize("domain", RUN_TASKS)
def test_the_data_reads_and_relabels_as_ogbench_s_loader(ogbench_files, domain):
    task, path = tasks.TASKS[RUN_TASKS[domain]], str(ogbench_files[domain])
    data, _ = tasks.load_dataset(task, tasks.make_env(task), dataset_path=path)
    # OGBench's own entry point, which also needs the -val file
    env, expected, _ = ogbench.make_env_and_datasets(task.name, dataset_path=path)
    tasks.remove_model_file(env)
    np.testing.assert_array_equal(data.observations, expected["observations"])
    np.testing.assert_array_equal(data.next_observations, expected["next_observations"])
    np.testing.assert_array_equal(data.actions, expected["actions"])
    np.testing.assert_array_equal(data.rewards, expected["rewards"])
    np.testing.assert_array_equal(data.terminals, expected["masks"] == 0)
    # each trajectory loses its last step, which has no next observation
    assert len(data.observations) == 2 * 59
    assert np.flatnonzero(data.episode_ends).tolist() == [58, 117]
    inside = ~data.episode_ends[:-1]
    np.testing.assert_array_equal(
        data.next_observations[:-1][inside], data.observations[1:][inside]
    )


def test_the_rewards_are_the_task_s_and_agree_with_the_online_env(ogbench_files):
    task = tasks.TASKS[RUN_TASKS["humanoidmaze"]]
    path, env = str(ogbench_files["humanoidmaze"]), tasks.make_env(task)
    _, key, position, *_ = np.random.get_state()
    data, _ = tasks.load_dataset(task, env, dataset_path=path)
    # loading leaves numpy's global generator, which the scripts seed, where it was
    assert (np.random.get_state()[1] == key).all() and np.random.get_state()[2] == position
    # steps 20-29 of the first trajectory start on task 2's goal: reward 0 and a terminal there, -1 elsewhere
    at_goal = np.zeros(len(data.rewards), dtype=bool)
    at_goal[20:30] = True
    np.testing.assert_array_equal(data.rewards, np.where(at_goal, 0.0, -1.0))
    np.testing.assert_array_equal(data.terminals, at_goal)
    task4 = tasks.TASKS[task.name.replace("task2", "task4")]
    other, _ = tasks.load_dataset(task4, tasks.make_env(task4), dataset_path=path)
    assert (other.rewards == -1).all() and not other.terminals.any()
    # the online env pays the same for the same state (OGBench's single-task envs judge the state before the step)
    env = tasks.make_env(task)
    env.reset(seed=0)
    env.unwrapped.set_xy(env.unwrapped.cur_goal_xy)
    *_, reward, terminated, _, info = env.step(np.zeros(21, np.float32))
    assert reward == 0 and terminated and tasks.episode_success(task, info)


def test_the_default_task_is_ogbench_s(ogbench_files):
    path = str(ogbench_files["humanoidmaze"])
    default = tasks.TASKS["humanoidmaze-medium-navigate-singletask-v0"]
    data = tasks.load_dataset(default, tasks.make_env(default), dataset_path=path)[0]
    task1 = tasks.TASKS["humanoidmaze-medium-navigate-singletask-task1-v0"]
    np.testing.assert_array_equal(
        data.rewards, tasks.load_dataset(task1, tasks.make_env(task1), dataset_path=path)[0].rewards
    )


def test_a_failed_download_leaves_nothing(tmp_path, monkeypatch, capsys):
    # past the reachability check, OGBench's downloader itself fails here (no name resolution): its folder goes too
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(
        tasks.socket,
        "create_connection",
        lambda *args, **kwargs: types.SimpleNamespace(close=print),
    )
    with pytest.raises(SystemExit) as stop:
        tasks.load_dataset(tasks.TASKS["scene-play-singletask-task1-v0"], None)
    error = capsys.readouterr().err
    assert stop.value.code == 2 and "downloading OGBench dataset scene-play-v0 failed" in error
    assert (
        "ogbench.download_datasets(['scene-play-v0'])" in error and list(tmp_path.iterdir()) == []
    )


@pytest.mark.parametrize("domain", RUN_TASKS)
def test_resolved_defaults(domain):
    args = types.SimpleNamespace(env_id=RUN_TASKS[domain], ant=None, offline_relabel_type=None, num_min_qs=None,
                                 init_temperature=None, rm_learning_starts=None)  # fmt: skip
    tasks.resolve_task(args)
    manipulation = domain in ("cube", "scene")
    assert args.offline_relabel_type == ("pred" if manipulation else "min")
    assert (args.num_min_qs, args.init_temperature) == ((2, 1.0) if manipulation else (1, 0.05))
    assert args.rm_learning_starts == (5_000 if manipulation else 10_000)


def test_an_unknown_name_lists_the_families_in_one_line(capsys):
    with pytest.raises(SystemExit) as stop:
        tasks.resolve_task(
            types.SimpleNamespace(env_id="cube-quadruple-play-singletask-v0", ant=None)
        )
    error = capsys.readouterr().err
    assert stop.value.code == 2 and len(error.strip().splitlines()) == 1
    assert "antmaze-large-diverse-v2" in error and "cube-{single,double,triple}-play" in error
    assert "humanoidmaze-medium-navigate-singletask-task1-v0" not in error  # families, not 72 names


def test_files_ogbench_cannot_relabel_are_refused_in_one_line(ogbench_files, tmp_path, capsys):
    task = tasks.TASKS[RUN_TASKS["scene"]]
    with np.load(ogbench_files["scene"]) as file:
        columns = {key: file[key] for key in file.files}
    np.savez(
        tmp_path / "no_buttons.npz", **{k: v for k, v in columns.items() if k != "button_states"}
    )
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file" * 10)
    cases = [(tmp_path / "no_buttons.npz", "lacks ['button_states']"), (tmp_path / "garbage.npz", "cannot read"),
             (tmp_path, "reads OGBench's .npz files")]  # fmt: skip
    for path, message in cases:
        with pytest.raises(SystemExit) as stop:
            tasks.load_dataset(task, None, dataset_path=str(path))
        error = capsys.readouterr().err
        assert stop.value.code == 2 and message in error, error
        assert len(error.strip().splitlines()) == 1


def test_without_data_the_run_is_refused_in_one_line_leaving_nothing(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    result = run_script("explore_baseline.py", "--env", "cube-double-play-singletask-task3-v0", cwd=tmp_path / "run",
                        check=False, env={"HOME": str(home)})  # fmt: skip
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "ogbench.download_datasets(['cube-double-play-v0'])" in result.stderr
    assert str(home / ".ogbench" / "data") in result.stderr and "--dataset-path" in result.stderr
    assert list(home.iterdir()) == [] and list((tmp_path / "run").iterdir()) == []


# Scene runs the code paths of Cube (no maze, subtask rewards) at about twice the cost of all of Cube's runs (752-step
# evaluations of a slower env), so one script runs there: SUPE, whose skills must divide the episode
SCRIPT_RUNS = [(s, d) for s in SCRIPTS for d in ("humanoidmaze", "antsoccer", "cube")] + [
    ("supe.py", "scene")
]


@pytest.mark.parametrize("script, domain", SCRIPT_RUNS)
def test_every_script_runs_on_every_domain(ogbench_files, script, domain, tmp_path):
    name, path = RUN_TASKS[domain], ogbench_files[domain]
    run_script(script, "--env", name, "--dataset-path", path, *SCRIPTS[script], cwd=tmp_path)
    scalars = read_scalars(only_run(tmp_path))
    assert [step for step, _ in scalars["eval/success_rate"]] == [0, 104]
    assert (
        "losses/qf_loss" in scalars and "charts/episodic_return" not in scalars
    )  # no episode ended
    assert all(np.isfinite(value) for values in scalars.values() for _, value in values)
    # coverage of the maze's cells where there is a maze
    assert ("charts/coverage" in scalars) == (domain in ("humanoidmaze", "antsoccer"))
