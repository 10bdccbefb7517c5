"""The D4RL ant (the paper's AntMaze): its physics read back from the compiled model, D4RL's observation layout, maze
frame, goal and success radius, and D4RL-frame data (D4RL .hdf5, OGBench .npz) that picks this ant by itself."""

import dataclasses

import h5py
import mujoco
import numpy as np
import pytest
from conftest import only_run, read_scalars, run_script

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
