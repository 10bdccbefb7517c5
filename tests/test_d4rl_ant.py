"""The D4RL ant (the paper's AntMaze): its physics read back from the compiled model, D4RL's observation layout, maze
frame, goal and success radius, and D4RL-frame data (D4RL .hdf5, OGBench .npz) that picks this ant by itself; AntMaze
ultra (TAP's maze, SUPE's goals) with TAP's .hdf5 layout and the data made here."""

import copy
import dataclasses
import os
import pickle
import subprocess

import gymnasium as gym
import h5py
import mujoco
import numpy as np
import pytest
from conftest import (
    REPO,
    SKILL_TINY,
    check_resume_at_an_episode_end,
    import_script,
    only_run,
    read_scalars,
    run_script,
)

import tasks  # noqa: E402  (the repository is on sys.path via conftest)


def d4rl_task(name):
    return dataclasses.replace(tasks.TASKS[name], ant="d4rl")


def test_physics_is_the_d4rl_ant():
    env = tasks.make_env(d4rl_task("antmaze-medium-diverse-v2"))
    model = env.unwrapped.model
    assert model.opt.timestep == 0.02 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert env.unwrapped.frame_skip == 5 and env.unwrapped.dt == pytest.approx(0.1)
    # D4RL: ctrlrange +-30, gear 1
    np.testing.assert_array_equal(model.actuator_gear[:, 0], np.full(8, 30.0))
    np.testing.assert_array_equal(model.actuator_ctrlrange, np.tile([-1.0, 1.0], (8, 1)))
    # the ant's own geoms (not floor, walls)
    ant_geoms = [i for i in range(model.ngeom) if model.geom_bodyid[i] > 0]
    np.testing.assert_allclose(
        model.geom_solref[ant_geoms], np.tile([0.02, 1.0], (len(ant_geoms), 1))
    )
    np.testing.assert_allclose(
        model.geom_solimp[ant_geoms, :3], np.tile([0.8, 0.8, 0.01], (len(ant_geoms), 1))
    )
    assert env.action_space.shape == (8,) and env.observation_space.shape == (29,)


def test_a_seeded_episode_is_pinned_and_the_walls_collide():
    # made with the class built from OGBench's ant.xml by hand, before it subclassed OGBench's AntEnv
    env = tasks.make_env(d4rl_task("antmaze-medium-diverse-v2"))
    obs, _ = env.reset(seed=7)
    for t in range(50):
        obs, *_ = env.step(np.sin(np.arange(8) + 0.3 * t))
    pinned = [-1.0489541292, -0.2931870818, 0.5120375752, 0.5741431713, -0.0620776303, -0.0807451308,
              -0.8123953342, -0.1910238266]  # fmt: skip
    np.testing.assert_allclose(obs[:8], pinned, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(env.unwrapped.goal, [20.6378751076, 20.5027704482], rtol=1e-9)
    model = env.unwrapped.model
    walls = [i for i in range(model.ngeom) if model.geom_size[i][2] == 1]
    # the ant's geoms have conaffinity 0 (OGBench's default): a wall must set both to collide
    wall_cells = sum(
        cell == 1 for row in tasks.TASKS["antmaze-medium-diverse-v2"].maze_map for cell in row
    )
    assert len(walls) == wall_cells and all(model.geom_contype[walls] == 1)
    assert all(model.geom_conaffinity[walls] == 1)


def test_the_d4rl_ant_copies_and_pickles_whole():
    np.random.seed(3)
    env = tasks.D4RLAntMaze(tasks.TASKS["antmaze-ultra-diverse-v0"].maze_map, goal_per_env=True)
    env.reset(seed=1)
    for copied in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        assert np.array_equal(copied.goal, env.goal) and copied.model.ngeom == env.model.ngeom
        action = np.full(8, 0.3)
        assert np.array_equal(copied.step(action)[0], copy.deepcopy(env).step(action)[0])


def test_observation_frame_goal_and_success_radius_are_d4rls():
    task = d4rl_task("antmaze-medium-diverse-v2")
    env = tasks.make_env(task)
    obs, _ = env.reset(seed=3)
    data = env.unwrapped.data
    # 15 qpos ++ 14 qvel
    np.testing.assert_allclose(obs, np.concatenate([data.qpos, data.qvel]).astype(np.float32))
    assert np.abs(obs[:2]).max() <= 0.1  # the start cell (1, 1) is D4RL's origin, plus U(-0.1, 0.1)
    model = env.unwrapped.model
    blocks = {
        tuple(np.round(model.geom_pos[i][:2]).astype(int))
        for i in range(model.ngeom)
        if model.geom_size[i][2] == 1
    }
    walls = {
        (4 * j - 4, 4 * i - 4)
        for i, row in enumerate(task.maze_map)
        for j, cell in enumerate(row)
        if cell == 1
    }
    assert blocks == walls  # every wall where D4RL puts it: cell (i, j) at (4j - 4, 4i - 4)
    goals = []
    # the goal: the centre of cell (6, 6), (20, 20), plus U(0, 1) + U(0, 0.5), redrawn per reset
    for seed in range(20):
        env.reset(seed=seed)
        goals.append(env.unwrapped.goal.copy())
    goals = np.array(goals)
    assert (goals >= 20).all() and (goals <= 21.5).all() and len(np.unique(goals[:, 0])) == 20
    assert {tuple(int(v[0]) for v in tasks.maze_cell_of(task, goal)) for goal in goals} == {(6, 6)}
    unwrapped, outcomes = env.unwrapped, []
    # the ant moves a little during the step: judge the distance after it
    for distance in np.linspace(0.3, 1.2, 46):
        env.reset(seed=0)
        qpos = unwrapped.data.qpos.copy()
        qpos[:2] = unwrapped.goal + [distance, 0.0]
        unwrapped.set_state(qpos, np.zeros(unwrapped.model.nv))
        _, reward, terminated, _, info = env.step(np.zeros(8))
        after = np.linalg.norm(unwrapped.data.qpos[:2] - unwrapped.goal)
        assert info["success"] == (after <= 0.5) == terminated == (reward == 1.0), (distance, after)
        outcomes.append((after, info["success"]))
    # D4RL's 0.5, not gymnasium's 0.45
    assert any(0.45 < after <= 0.5 and success for after, success in outcomes)
    assert any(not success for _, success in outcomes)


def write_d4rl_frame_file(path, num_episodes=6, steps=100, seed=0):
    """Random-action episodes of the D4RL ant in the tiny corridor, in D4RL's .hdf5 layout (timeouts, no next obs)."""
    env = tasks.make_env(d4rl_task("antmaze-tiny-v0"))
    env.action_space.seed(seed)
    rng, unwrapped = np.random.default_rng(seed), env.unwrapped
    columns = {key: [] for key in ("observations", "actions", "rewards", "terminals", "timeouts")}
    for episode in range(num_episodes):
        env.reset(seed=seed + episode)
        qpos = unwrapped.data.qpos.copy()
        # anywhere along the corridor, cells (1, 1) to (1, 3)
        qpos[:2] = rng.uniform([-1.5, -1.5], [9.5, 1.5])
        unwrapped.set_state(qpos, unwrapped.data.qvel)
        obs = np.concatenate([unwrapped.data.qpos, unwrapped.data.qvel]).astype(np.float32)
        for t in range(steps):
            action = env.action_space.sample()
            next_obs, reward, terminated, _, _ = env.step(action)
            for key, value in zip(columns, (obs, action, reward, terminated, t == steps - 1)):
                columns[key].append(value)
            obs = next_obs
            if terminated:
                obs, _ = env.reset()
    with h5py.File(path, "w") as file:
        for key, values in columns.items():
            file.create_dataset(key, data=np.array(values))
    return columns


def test_a_d4rl_frame_file_picks_the_d4rl_ant_and_lands_in_free_cells(tmp_path, capsys):
    columns = write_d4rl_frame_file(tmp_path / "d4rl.hdf5")
    task = tasks.TASKS["antmaze-tiny-v0"]  # the gymnasium ant by default
    data, data_task = tasks.load_dataset(
        task, tasks.make_env(task), dataset_path=str(tmp_path / "d4rl.hdf5")
    )
    assert data_task.ant == "d4rl" and "running the D4RL ant" in capsys.readouterr().out
    rows, cols = tasks.maze_cell_of(data_task, data.observations[:, :2])
    assert all(task.maze_map[r][c] != 1 for r, c in zip(rows, cols))
    # read in gymnasium-robotics' frame, a fifth of them would lie in walls: the frames really differ
    rows, cols = tasks.maze_cell_of(task, data.observations[:, :2])
    assert (
        np.mean(
            [
                task.maze_map[r][c] == 1 if 0 <= r < 3 and 0 <= c < 5 else True
                for r, c in zip(rows, cols)
            ]
        )
        > 0.1
    )
    # OGBench's .npz (terminals mark trajectory ends, no rewards) reads as the same transitions
    ends = np.array(columns["timeouts"], dtype=bool)
    observations = np.array(columns["observations"])
    np.savez(tmp_path / "ogbench.npz", observations=observations, actions=np.array(columns["actions"]), terminals=ends,
             qpos=observations[:, :15], qvel=observations[:, 15:])  # fmt: skip
    from_npz, npz_task = tasks.load_dataset(
        task, tasks.make_env(task), dataset_path=str(tmp_path / "ogbench.npz")
    )
    assert npz_task.ant == "d4rl" and "OGBench dataset" in capsys.readouterr().out
    np.testing.assert_array_equal(from_npz.observations, data.observations)
    np.testing.assert_array_equal(from_npz.episode_ends, data.episode_ends)


def test_data_picks_its_ant_and_a_forced_ant_that_does_not_hold_it_is_refused_with_the_fix(capsys):
    # the gymnasium ant unless --ant or the data says otherwise
    task = tasks.TASKS["antmaze-medium-diverse-v2"]
    free = [
        (i, j) for i, row in enumerate(task.maze_map) for j, cell in enumerate(row) if cell != 1
    ]
    rows, cols = len(task.maze_map), len(task.maze_map[0])
    # the free cells' centres
    xy = {"d4rl": np.array([(4 * j - 4, 4 * i - 4) for i, j in free], dtype=float),
          "gymnasium": np.array([(4 * j + 2 - 2 * cols, 2 * rows - 4 * i - 2) for i, j in free], dtype=float)}  # fmt: skip
    for ant, other in (("d4rl", "gymnasium"), ("gymnasium", "d4rl")):
        assert tasks.ant_of_the_data(task, xy[ant], "data").ant == ant
        forced = dataclasses.replace(task, ant=other)
        with pytest.raises(SystemExit):
            tasks.ant_of_the_data(forced, xy[ant], "data", requested=other)
        assert (
            f"the data lies in the {ant} ant's frame (100% there): pass --ant {ant}"
            in capsys.readouterr().err
        )
    with pytest.raises(SystemExit):  # in neither frame
        tasks.ant_of_the_data(task, xy["d4rl"] + 100, "data")
    assert "the data belongs to another maze" in capsys.readouterr().err


def test_scripts_run_on_the_d4rl_ant_from_a_d4rl_file(tmp_path):
    write_d4rl_frame_file(tmp_path / "d4rl.hdf5")
    tiny = ["--total-timesteps", 250, "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 1,
            "--num-qs", 2, "--eval-frequency", 150, "--eval-episodes", 1]  # fmt: skip
    result = run_script("explore_baseline.py", "--env", "antmaze-tiny-v0", "--dataset-path", tmp_path / "d4rl.hdf5", *tiny,
                        cwd=tmp_path / "auto")  # fmt: skip
    assert "running the D4RL ant" in result.stdout
    assert "losses/qf_loss" in read_scalars(only_run(tmp_path / "auto"))
    refused = run_script("explore_baseline.py", "--env", "antmaze-tiny-v0", "--dataset-path", tmp_path / "d4rl.hdf5",
                         "--ant", "gymnasium", *tiny, cwd=tmp_path / "forced", check=False)  # fmt: skip
    assert (
        refused.returncode == 2
        and "--ant gymnasium" in refused.stderr
        and "Traceback" not in refused.stderr
    )
    # the fix
    assert "the data lies in the d4rl ant's frame (100% there): pass --ant d4rl" in refused.stderr
    assert not (tmp_path / "forced" / "runs").exists()
    wrong_domain = run_script(
        "explore_baseline.py",
        "--env",
        "pointmaze-umaze-v2",
        "--ant",
        "d4rl",
        cwd=tmp_path,
        check=False,
    )
    assert wrong_domain.returncode == 2 and "applies to antmaze tasks only" in wrong_domain.stderr


def test_skills_made_on_the_d4rl_ant_stay_with_it(tmp_path):
    write_d4rl_frame_file(tmp_path / "d4rl.hdf5")
    tiny = ["--offline-steps", 20, "--vae-log-frequency", 10, "--vae-batch-size", 16, "--vae-hidden-dim", 16,
            "--total-timesteps", 200, "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 1,
            "--updates-per-step", 1, "--num-qs", 2, "--eval-frequency", 200, "--eval-episodes", 1]  # fmt: skip
    result = run_script("supe.py", "--env", "antmaze-tiny-v0", "--dataset-path", tmp_path / "d4rl.hdf5", *tiny,
                        cwd=tmp_path / "supe")  # fmt: skip
    assert "running the D4RL ant" in result.stdout
    skills = only_run(tmp_path / "supe") / "skills.pt"
    # without data, the run is on the gymnasium ant unless --ant says otherwise: the skills refuse to move
    refused = run_script("online_traj_skill.py", "--env", "antmaze-tiny-v0", "--skill-checkpoint", skills, *tiny,
                         cwd=tmp_path / "other", check=False)  # fmt: skip
    assert refused.returncode == 2 and "another maze or ant (--ant)" in refused.stderr
    accepted = run_script("online_traj_skill.py", "--env", "antmaze-tiny-v0", "--skill-checkpoint", skills, "--ant", "d4rl",
                          *tiny, cwd=tmp_path / "same")  # fmt: skip
    assert "pretraining skipped" in accepted.stdout


HILP_TINY = ["--offline-steps", 40, "--hilp-log-frequency", 20, "--hilp-batch-size", 64, "--hilp-hidden-dim", 16,
             *SKILL_TINY[8:]]  # fmt: skip


@pytest.mark.parametrize("script", ["online_traj_skill.py", "supe.py", "hilp_offline.py"])
def test_a_resumed_skill_run_stays_on_the_ant_its_data_picked(script, tmp_path):
    # online, these runs read no data (supe.py and hilp_offline.py: --offline-ratio 0): the
    # checkpoint keeps the ant
    write_d4rl_frame_file(tmp_path / "d4rl.hdf5")
    tiny = HILP_TINY if script == "hilp_offline.py" else SKILL_TINY
    no_offline_data = ["--offline-ratio", 0] if script != "online_traj_skill.py" else []
    args = [
        "--env",
        "antmaze-tiny-v0",
        "--dataset-path",
        tmp_path / "d4rl.hdf5",
        *tiny,
        *no_offline_data,
    ]
    check_resume_at_an_episode_end(script, args, tmp_path)


# AntMaze ultra: TAP's 12 x 16 maze (SUPE's wilcoxsonm21/d4rl ULTRA_MAZE_TEST*), on the D4RL ant only
ULTRA_ROWS = ("1111111111111111", "1000000010000001", "1011101010110101", "1011101000010101",
              "1000101101110101", "1010001000000001", "1000100010111011", "1010111010001011",
              "1000000010100001", "1101101000111101", "1101001010000001", "1111111111111111")  # fmt: skip
ULTRA_GOALS = {"": (10, 14), "-2": (1, 14), "-3": (8, 1), "-4": (8, 7)}


def ultra_tasks():
    return [
        (tasks.TASKS[f"antmaze-ultra-{data}-v0{suffix}"], cell, data)
        for suffix, cell in ULTRA_GOALS.items()
        for data in ("diverse", "play")
    ]


def test_the_ultra_tasks_are_taps_maze_with_supes_start_and_goals_where_d4rl_puts_them():
    walls = {
        (4 * j - 4, 4 * i - 4)
        for i, row in enumerate(ULTRA_ROWS)
        for j, c in enumerate(row)
        if c == "1"
    }
    assert len(walls) == 12 * 16 - 89  # 89 free cells
    for task, goal_cell, data in ultra_tasks():
        assert task.ant == "d4rl" and task.max_episode_steps == 2000, task.name
        assert [[int(cell == 1) for cell in row] for row in task.maze_map] == [
            [int(c) for c in row] for row in ULTRA_ROWS
        ]
        assert task.maze_map[1][1] == "r" and task.maze_map[goal_cell[0]][goal_cell[1]] == "g"
        assert task.dataset_id == f"local/antmaze/ultra-{data}-d4rl-ant-v0"
        env = tasks.make_env(task)
        assert env.observation_space.shape == (29,) and env.action_space.shape == (8,)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (29,) and np.abs(obs[:2]).max() <= 0.1  # cell (1, 1) is D4RL's origin
        model = env.unwrapped.model
        blocks = {tuple(np.round(model.geom_pos[i][:2]).astype(int)) for i in range(model.ngeom)
                  if model.geom_size[i][2] == 1}  # fmt: skip
        assert blocks == walls
        # the goal: the centre of the goal cell, (4j - 4, 4i - 4), plus U(0, 1) + U(0, 0.5) per coordinate
        offset = env.unwrapped.goal - np.array([4 * goal_cell[1] - 4, 4 * goal_cell[0] - 4])
        assert (offset >= 0).all() and (offset <= 1.5).all(), (task.name, env.unwrapped.goal)
    env = tasks.make_env(tasks.TASKS["antmaze-ultra-diverse-v0"])
    env.reset(seed=0)
    # truncated at step 2000, not at the other mazes' 1000
    ends = [env.step(np.zeros(8))[3] for _ in range(2000)]
    assert ends.index(True) == 1999


def test_the_ultra_goal_is_drawn_once_per_env_and_the_v2_mazes_still_redraw_it_at_every_reset():
    task, centre = tasks.TASKS["antmaze-ultra-diverse-v0-3"], np.array([0.0, 28.0])  # cell (8, 1)
    np.random.seed(7)  # as D4RL's v0 envs: drawn in the constructor, from numpy's global generator
    expected = [
        centre + np.random.uniform(0, 1, 2) + np.random.uniform(0, 0.5, 2) for _ in range(2)
    ]
    np.random.seed(7)
    train_env, eval_env = tasks.make_env(task), tasks.make_env(task, eval_env=True)
    for env, goal in zip((train_env, eval_env), expected):
        for seed in range(3):  # no reset moves it
            env.reset(seed=seed)
            np.testing.assert_array_equal(env.unwrapped.goal, goal)
    assert not np.array_equal(expected[0], expected[1])  # the two envs keep goals of their own
    # medium (D4RL's v2): redrawn at every reset from the env's own seeded generator, in this order, bit for bit
    env = tasks.make_env(d4rl_task("antmaze-medium-diverse-v2"))
    for seed in (3, 4):
        np.random.seed(seed)  # numpy's global generator plays no part
        env.reset(seed=3)
        rng = gym.utils.seeding.np_random(3)[0]
        rng.uniform(-0.1, 0.1, 15), rng.standard_normal(14)  # the start noise comes first
        goal = np.array([20.0, 20.0]) + rng.uniform(0, 1, 2) + rng.uniform(0, 0.5, 2)
        np.testing.assert_array_equal(env.unwrapped.goal, goal)


def write_tap_ultra_file(path, episodes=3, steps=80, seed=0):
    """Random-action episodes of the D4RL ant in the ultra maze, in the layout of TAP's
    Ant_maze_ultra_noisy_multistart_True_multigoal_True_sparse.hdf5 (TAP's d4rl fork: generate_ant_maze_datasets.py,
    then relabel_antmaze_rewards.py): observations, actions, rewards and terminals as float32 (relabelled: 1 within
    0.5 m of the eval goal at the next state), timeouts as bool at each episode's last step, infos/goal, infos/qpos,
    infos/qvel, all gzip-compressed. Starts anywhere in the free cells (multistart), one of them at the goal."""
    task = tasks.TASKS["antmaze-ultra-diverse-v0"]
    env, rng = tasks.make_env(task), np.random.default_rng(seed)
    env.action_space.seed(seed)
    unwrapped = env.unwrapped
    free = [
        (i, j) for i, row in enumerate(task.maze_map) for j, cell in enumerate(row) if cell != 1
    ]
    target = np.array([52.5, 36.5])
    columns = {
        key: []
        for key in ("observations", "actions", "timeouts", "infos/goal", "infos/qpos", "infos/qvel")
    }
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        i, j = free[rng.integers(len(free))]
        qpos = unwrapped.data.qpos.copy()
        qpos[:2] = target if episode == 0 else (4 * j - 4, 4 * i - 4) + rng.uniform(0, 1, 2)
        unwrapped.set_state(qpos, unwrapped.data.qvel)
        for t in range(steps):
            data = unwrapped.data
            columns["observations"].append(np.concatenate([data.qpos, data.qvel]))
            (
                columns["infos/qpos"].append(data.qpos.copy()),
                columns["infos/qvel"].append(data.qvel.copy()),
            )
            (
                columns["actions"].append(env.action_space.sample()),
                columns["infos/goal"].append(target),
            )
            columns["timeouts"].append(t == steps - 1)
            unwrapped.do_simulation(
                columns["actions"][-1], unwrapped.frame_skip
            )  # never ends at the goal
    observations = np.array(columns["observations"], dtype=np.float32)
    reached = (np.linalg.norm(observations[1:, :2] - target, axis=1) <= 0.5).astype(np.float32)
    columns["rewards"] = columns["terminals"] = np.concatenate([reached, [0.0]]).astype(np.float32)
    with h5py.File(path, "w") as file:
        for key, values in columns.items():
            dtype = bool if key == "timeouts" else np.float32
            file.create_dataset(key, data=np.array(values, dtype=dtype), compression="gzip")
    return {key: np.array(values) for key, values in columns.items()}


def test_taps_ultra_file_loads_on_the_d4rl_ant(tmp_path, capsys):
    columns = write_tap_ultra_file(tmp_path / "ultra.hdf5")
    with h5py.File(
        tmp_path / "ultra.hdf5"
    ) as file:  # the layout of TAP's file, a group of infos included
        assert set(file) == {"observations", "actions", "rewards", "terminals", "timeouts", "infos"}
    task = tasks.TASKS["antmaze-ultra-diverse-v0"]
    data, data_task = tasks.load_dataset(
        task, tasks.make_env(task), dataset_path=str(tmp_path / "ultra.hdf5")
    )
    assert data_task == task and "lies in D4RL's maze frame" in capsys.readouterr().out
    # d4rl.qlearning_dataset: o_t paired with o_t+1 within an episode, the timeout steps dropped
    keep = ~columns["timeouts"]
    keep[-1] = False
    np.testing.assert_array_equal(
        data.observations, columns["observations"][keep].astype(np.float32)
    )
    np.testing.assert_array_equal(
        data.next_observations, columns["observations"][1:][keep[:-1]].astype(np.float32)
    )
    np.testing.assert_array_equal(data.actions, columns["actions"][keep].astype(np.float32))
    assert data.observations.shape == (3 * 79, 29) and np.flatnonzero(
        data.episode_ends
    ).tolist() == [78, 157, 236]
    assert (
        data.rewards.sum() > 0 and (data.terminals == (data.rewards == 1)).all()
    )  # the episode at the goal
    rows, cols = tasks.maze_cell_of(task, data.observations[:, :2])
    assert all(task.maze_map[r][c] != 1 for r, c in zip(rows, cols))
    assert len(set(zip(rows, cols))) >= 3  # multistart: the episodes lie in different cells


def test_ultra_runs_from_taps_file_and_refuses_what_it_cannot_run(tmp_path):
    write_tap_ultra_file(tmp_path / "ultra.hdf5")
    tiny = ["--total-timesteps", 200, "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 1,
            "--num-qs", 2, "--eval-frequency", 200, "--eval-episodes", 1]  # fmt: skip
    ran = run_script("explore_baseline.py", "--env", "antmaze-ultra-diverse-v0-4", "--dataset-path", tmp_path / "ultra.hdf5",
                     *tiny, cwd=tmp_path / "ran")  # fmt: skip
    assert "offline data: 237 transitions, 3 episodes" in ran.stdout
    scalars = read_scalars(only_run(tmp_path / "ran"))
    assert "losses/qf_loss" in scalars and "eval/success_rate" in scalars
    refused = run_script("explore_baseline.py", "--env", "antmaze-ultra-diverse-v0", "--ant", "gymnasium", "--dataset-path",
                         tmp_path / "ultra.hdf5", *tiny, cwd=tmp_path / "refused", check=False)  # fmt: skip
    assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
        "error: --ant gymnasium: antmaze-ultra-diverse-v0 runs on the D4RL ant only (--ant d4rl, or leave --ant out)"
    ]
    assert not (tmp_path / "refused" / "runs").exists()


def test_ultra_data_from_another_maze_or_of_another_size_is_refused_in_one_line(tmp_path, capsys):
    columns = write_tap_ultra_file(tmp_path / "ultra.hdf5", episodes=2, steps=20)
    task = tasks.TASKS["antmaze-ultra-diverse-v0"]
    with pytest.raises(SystemExit):
        tasks.ant_of_the_data(task, columns["observations"][:, :2] + 100, "data")
    assert (
        "lie in the free cells of antmaze-ultra-diverse-v0: the data belongs to another maze"
        in capsys.readouterr().err
    )
    # the free cells' centres in gymnasium-robotics' frame: no other ant to offer, the data is not in this maze
    free = [
        (i, j) for i, row in enumerate(task.maze_map) for j, cell in enumerate(row) if cell != 1
    ]
    gymnasium_frame = np.array([(4 * j + 2 - 32, 22 - 4 * i) for i, j in free], dtype=float)
    with pytest.raises(SystemExit):
        tasks.ant_of_the_data(task, gymnasium_frame, "data")
    assert "the data belongs to another maze" in capsys.readouterr().err
    with h5py.File(tmp_path / "body.hdf5", "w") as file:  # 27 dims: the ant's body without its xy
        for key in ("actions", "rewards", "terminals", "timeouts"):
            file.create_dataset(key, data=columns[key])
        file.create_dataset("observations", data=columns["observations"][:, 2:])
    with pytest.raises(SystemExit):
        tasks.load_dataset(task, tasks.make_env(task), dataset_path=str(tmp_path / "body.hdf5"))
    error = capsys.readouterr().err
    assert "has observation size 27" in error and "antmaze-ultra-diverse-v0 has 29" in error
    assert len(error.strip().splitlines()) == 1


def test_the_generator_makes_ultra_data_that_the_ultra_tasks_load_by_default(tmp_path, monkeypatch):
    import minari
    import torch

    trainer = import_script("tools/train_ant_expert")
    torch.manual_seed(0)
    expert = tmp_path / "actor.pt"
    trainer.save_actor(expert, trainer.Actor(29, 8, 16), trainer.Args(hidden_dim=16), 29, 8, 0)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    result = run_script("tools/make_maze_dataset.py", "--env", "antmaze-ultra-diverse-v0", "--num-steps", 300,
                        "--episode-length", 100, "--expert", expert, cwd=tmp_path)  # fmt: skip
    assert "wrote local/antmaze/ultra-diverse-d4rl-ant-v0: 3 episodes, 300 steps" in result.stdout
    assert "/89 free cells visited" in result.stdout
    task = tasks.TASKS["antmaze-ultra-diverse-v0-2"]  # every goal variant reads the same data
    data, data_task = tasks.load_dataset(task, tasks.make_env(task))
    assert data_task == task and data.observations.shape == (300, 29)
    assert np.flatnonzero(data.episode_ends).tolist() == [99, 199, 299]
    starts = data.observations[[0, 100, 200], :2]
    assert len(set(zip(*tasks.maze_cell_of(task, starts)))) > 1  # starts in random free cells
    goals = np.concatenate(
        [e.infos["goal"] for e in minari.load_dataset(task.dataset_id).iterate_episodes()]
    )
    rows, cols = tasks.maze_cell_of(task, goals)
    assert all(task.maze_map[r][c] != 1 for r, c in zip(rows, cols))
    refused = subprocess.run(["bash", str(REPO / "benchmark/ant_data.sh")], capture_output=True, text=True,
                             env={**os.environ, "MAZE": "huge"})  # fmt: skip
    assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
        "error: MAZE=huge is not a maze with AntMaze data; valid: medium, large, ultra"
    ]
