"""tools/: the maze dataset generator (determinism, episode structure, planner) and the curve/table report."""

import os
import re
import shlex
import signal
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

import tasks  # noqa: E402  (the repository is on sys.path via conftest)


def make_dataset(dataset_id, seed, tmp_path):
    flags = ["--env", "pointmaze-umaze-v2", "--num-steps", "2500", "--episode-length", "1000", "--seed", str(seed),
             "--dataset-id", dataset_id]  # fmt: skip
    result = subprocess.run([sys.executable, str(REPO / "tools" / "make_maze_dataset.py"), *flags], check=True,
                            cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert "Warning" not in result.stderr, result.stderr  # Minari's metadata warnings included
    task = tasks.TASKS["pointmaze-umaze-v2"]
    return tasks.load_dataset(task, tasks.make_env(task), dataset_id)[0]


def test_generator_is_deterministic_with_d4rl_diverse_episode_structure(datasets, tmp_path):
    import minari

    first, second = (
        make_dataset("test/gen/a-v0", 0, tmp_path),
        make_dataset("test/gen/b-v0", 0, tmp_path),
    )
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
    # infos: the goal in force at each action and whether the action reached it (the env's own flag would test the
    # next goal, and the observation's desired_goal lags a switch by one step)
    infos = episodes[0].infos
    assert infos["goal"].shape == (1001, 2) and infos["success"].shape == (1001,)
    np.testing.assert_array_equal(infos["success"][1:], episodes[0].rewards > 0)
    # goal[t + 1] differs from goal[t]
    switches = np.flatnonzero((infos["goal"][1:] != infos["goal"][:-1]).any(1))
    # when reached
    assert len(switches) > 3 and switches.tolist() == np.flatnonzero(infos["success"][1:]).tolist()
    # stale (P6)
    assert (episodes[0].observations["desired_goal"][switches + 1] == infos["goal"][switches]).all()
    cells = set(
        zip(*tasks.maze_cell_of(tasks.TASKS["pointmaze-umaze-v2"], first.observations[:, :2]))
    )
    assert cells == {(1, 1), (1, 2), (1, 3), (2, 3), (3, 1), (3, 2), (3, 3)}
    # the task's start and goal, ending at the goal
    eval_env = tasks.remove_model_file(dataset.recover_environment(eval_env=True)).unwrapped
    assert eval_env.continuing_task is False and eval_env.maze.maze_map[3][1] == "g"


def test_planner_waypoints_follow_the_maze():
    sys.path.insert(0, str(REPO / "tools"))
    import make_maze_dataset

    task = tasks.TASKS["pointmaze-umaze-v2"]
    planner = make_maze_dataset.WaypointPlanner(task.maze_map, scale=1.0)
    start, goal = planner.centre_of((1, 1)), planner.centre_of((3, 1)) + 0.1
    # the U maze: from (1,1) the way to (3,1) goes right first, not through the wall below
    assert planner.cell_of(planner.waypoint(start, goal)) == (1, 2)
    assert planner.cell_of(planner.waypoint(planner.centre_of((2, 3)), goal)) == (3, 3)
    # the final leg: the goal itself
    np.testing.assert_allclose(planner.waypoint(planner.centre_of((3, 1)), goal), goal)


def load_tool(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TINY_EXPLORE = ("--total-timesteps 200 --learning-starts 100 --batch-size 16 --hidden-dim 16 --utd-ratio 1 --num-qs 2 "
                "--eval-frequency 100 --eval-episodes 1 --offline-ratio 0 --no-rnd-offline")  # fmt: skip


def test_runner_expands_skips_and_resumes(tmp_path):
    runner = load_tool("benchmark")
    out = tmp_path / "sweep"
    base = ["--out", str(out), "--tasks", "pointmaze-tiny-v0", "--seeds", "1", "2", "--checkpoint-frequency", "100",
            "--methods", "Online=explore_baseline.py", f"--extra={TINY_EXPLORE}"]  # fmt: skip
    args = runner.tyro.cli(runner.Args, args=base)
    runs = runner.expand(args)
    two_methods = runner.tyro.cli(
        runner.Args, args=[*base, "--methods", "A=supe.py", "B=hilp_offline.py"]
    )
    assert [(r.method, r.seed) for r in runner.expand(two_methods)] == [
        ("A", 1),
        ("B", 1),
        ("A", 2),
        ("B", 2),
    ]
    assert [(r.method, r.task, r.seed) for r in runs] == [
        ("Online", "pointmaze-tiny-v0", 1),
        ("Online", "pointmaze-tiny-v0", 2),
    ]
    assert runs[0].argv[:5] == ["explore_baseline.py", "--env", "pointmaze-tiny-v0", "--seed", "1"]
    assert "--checkpoint-frequency" in runs[0].argv and runs[0].state() == "pending"
    templated = runner.tyro.cli(
        runner.Args,
        args=[*base, "--methods", "S=supe.py --skill-checkpoint skills/{task}/{seed}.pt"],
    )
    assert os.path.abspath("skills/pointmaze-tiny-v0/2.pt") in runner.expand(templated)[1].argv
    command = [sys.executable, str(REPO / "tools" / "benchmark.py"), *base, "--workers", "2"]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert (
        all(r.state() == "done" for r in runs)
        and (out / "Online" / "pointmaze-tiny-v0" / "seed1" / "command.txt").exists()
    )
    again = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True)
    assert "2 runs, 2 done, 0 to run" in again.stdout
    # an interrupted run: no `done` marker but a checkpoint -> the runner resumes it with --resume
    (out / "Online" / "pointmaze-tiny-v0" / "seed2" / "done").unlink()
    assert runs[1].state() == "resumable"
    subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, check=True)
    first, resumed = (
        (out / "Online" / "pointmaze-tiny-v0" / "seed2" / "command.txt").read_text().splitlines()
    )
    assert "--resume" not in first and resumed == first + f" --resume {runs[1].checkpoint()}"
    assert runs[1].state() == "done" and (out / "Online" / "method.txt").read_text() == "Online\n"
    # each start records the code that ran it: the checkout's commit, marked if a tracked file was changed
    git = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    changed = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                             capture_output=True, text=True).stdout.strip()  # fmt: skip
    version = (
        git.stdout.strip() + (" with uncommitted changes" if changed else "")
        if git.returncode == 0
        else "unknown"
    )
    code = (out / "Online" / "pointmaze-tiny-v0" / "seed2" / "code.txt").read_text().splitlines()
    assert len(code) == 2 and all(line.startswith(version) for line in code), code
    # the same folders with other flags: refused with one line, nothing reruns; another checkpoint frequency is fine
    commands = (out / "Online" / "pointmaze-tiny-v0" / "seed2" / "command.txt").read_text()
    changed = subprocess.run([*command[:-2], f"--extra={TINY_EXPLORE} --learning-starts 50"], cwd=tmp_path,
                             capture_output=True, text=True)  # fmt: skip
    assert (
        changed.returncode == 2 and "2 run folders were started with other flags" in changed.stderr
    )
    assert (out / "Online" / "pointmaze-tiny-v0" / "seed2" / "command.txt").read_text() == commands
    same = subprocess.run(
        [*command, "--checkpoint-frequency", "50"], cwd=tmp_path, capture_output=True, text=True
    )
    assert same.returncode == 0 and "2 runs, 2 done, 0 to run" in same.stdout


def test_runner_reports_a_failure_and_starts_a_run_that_never_logged_again(tmp_path):
    out = tmp_path / "sweep"
    base = [sys.executable, str(REPO / "tools" / "benchmark.py"), "--out", str(out), "--tasks", "pointmaze-tiny-v0",
            "--seeds", "1", "--checkpoint-frequency", "100", "--methods", "Online=explore_baseline.py"]  # fmt: skip
    bad = subprocess.run(
        [*base, f"--extra={TINY_EXPLORE} --gamma 2"], cwd=tmp_path, capture_output=True, text=True
    )
    assert bad.returncode == 1 and "start Online pointmaze-tiny-v0 seed 1" in bad.stdout
    assert (
        "FAILED Online pointmaze-tiny-v0 seed 1 (exit 2" in bad.stdout
        and "--gamma 2.0 is outside" in bad.stdout
    )
    fixed = subprocess.run(
        [*base, f"--extra={TINY_EXPLORE}"], cwd=tmp_path, capture_output=True, text=True
    )
    assert fixed.returncode == 0 and "done  Online pointmaze-tiny-v0 seed 1" in fixed.stdout, (
        fixed.stdout + fixed.stderr
    )
    folder = out / "Online" / "pointmaze-tiny-v0" / "seed1"
    assert (
        "--gamma" not in (folder / "command.txt").read_text()
        and (folder / "failed_start_log.txt").exists()
    )


def test_runner_makes_path_flags_absolute(tmp_path, monkeypatch):
    runner = load_tool("benchmark")
    monkeypatch.chdir(tmp_path)
    args = runner.tyro.cli(runner.Args, args=["--methods", "S=supe.py --skill-checkpoint skills/{seed}.pt",
                                              "--extra=--dataset-path=data/d.hdf5 --exp-name x"])  # fmt: skip
    argv = runner.expand(args)[0].argv
    assert (
        str(tmp_path / "skills" / "1.pt") in argv
        and f"--dataset-path={tmp_path / 'data' / 'd.hdf5'}" in argv
    )
    assert argv[argv.index("--exp-name") + 1] == "x"


def test_runner_submits_through_submitit(tmp_path):
    out = tmp_path / "sweep"
    command = [sys.executable, str(REPO / "tools" / "benchmark.py"), "--out", str(out), "--tasks", "pointmaze-tiny-v0",
               "--seeds", "3", "--methods", "Online=explore_baseline.py", f"--extra={TINY_EXPLORE}", "--slurm",
               "--local-executor"]  # fmt: skip
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert (
        "submitted 1 runs" in result.stdout
        and (out / "Online" / "pointmaze-tiny-v0" / "seed3" / "done").exists()
    )


def write_fake_run(folder, successes, first_goal, finished=True, coverage=None):
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(folder / "runs" / "fake"))
    for index, value in enumerate(successes):
        writer.add_scalar("eval/success_rate", value, index * 1000)
        # beside each evaluation, as the scripts log it on mazes
        if coverage is not None and index < len(coverage):
            writer.add_scalar("charts/coverage", coverage[index], index * 1000)
    if first_goal is not None:
        writer.add_scalar("charts/first_goal_env_step", first_goal, first_goal)
    writer.close()
    if finished:
        (folder / "done").write_text("")  # the runner's marker


def test_report_on_a_fake_sweep(tmp_path):
    sweep = tmp_path / "sweep"
    # 7 evaluations (env steps 0..6000); Slow's third seed never reaches the goal: censored at 6000
    curves = {
        "Fast": ([0, 0.5, 1, 1, 1, 1, 1.0], [1000, 1100, 1200]),
        "Slow": ([0, 0, 0, 0, 0, 0, 0.5], [5000, 5200, None]),
    }
    for task, shift in (("task-a", 0.0), ("task-b", -0.5)):
        for method, (success, goals) in curves.items():
            for seed, goal in enumerate(goals):
                # task-a is a maze: its coverage ends at 0.25, 0.5 and 0.75 for Fast's seeds, 0.2 for Slow's, whose seed 1
                # has not logged its last two yet (as a live run can lag); in task-b only Fast's seed 0 logs it
                coverage = np.linspace(0, 0.25 * (seed + 1) if method == "Fast" else 0.2, 7)
                coverage = coverage[:5] if (method, seed) == ("Slow", 1) else coverage
                coverage = coverage if task == "task-a" or (method, seed) == ("Fast", 0) else None
                folder = sweep / method / task / f"seed{seed}"
                write_fake_run(
                    folder, np.clip(np.array(success) + shift, 0, 1), goal, coverage=coverage
                )
    # still running: left out
    write_fake_run(sweep / "Fast" / "task-a" / "seed9", [0.0, 0.0], None, finished=False)
    # the runner's label of the folder Slow
    (sweep / "Slow" / "method.txt").write_text("Slow w/ Data\n")
    for code_file in sweep.glob("*/*/seed*/"):
        (code_file / "code.txt").write_text(("c" if code_file.name == "seed9" else "a") * 40 + "\n")
    (sweep / "Slow" / "task-b" / "seed2" / "code.txt").write_text(
        "a" * 40 + "\n" + "b" * 40 + " with uncommitted changes\n"
    )
    (sweep / "Slow" / "task-b" / "seed1" / "code.txt").write_text("unknown (not a git checkout)\n")
    out = tmp_path / "out"
    report = [sys.executable, str(REPO / "tools" / "report.py"), "--bootstrap", "200"]
    subprocess.run(
        [*report, "--sweep", str(sweep), "--out", str(out)], check=True, capture_output=True
    )
    table = (out / "first_goal.md").read_text()
    # Fast bold; Slow censored
    assert "| task-a | **1,100 [" in table and "| >5,400 [" in table and "**>" not in table
    # every pair's Welch p-value, Slow's never-reached seed counted as the run length
    from scipy import stats

    p_value = stats.ttest_ind([1000, 1100, 1200], [5000, 5200, 6000], equal_var=False).pvalue
    assert (
        f"| Fast | - | {p_value:.3f} |" in table
        and f"| Slow w/ Data | {p_value:.3f} | - |" in table
    )
    # Fast's first goals (1,000-1,200) came before the scripts' default --learning-starts of 5,000: named
    early = [
        line for line in table.splitlines() if line.startswith("First goals before env step 5,000")
    ]
    assert len(early) == 1 and early[0].count("Fast on task-") == 6 and "Slow" not in early[0]
    assert "Fast on task-a, seed 0, at 1,000;" in early[0]
    # which code made the reported runs: a run resumed by other code counts for both, an unfinished one for none
    assert (
        "; code: aaaaaaaaaa (11 runs), bbbbbbbbbb with uncommitted changes (1 run), unknown (not a git checkout) (1 run)."
        in table.splitlines()[0]
    )
    aggregate = (out / "aggregate.md").read_text()
    assert (
        "| Fast | 0.75 [" in aggregate and "| Slow w/ Data | 0.25 [" in aggregate
    )  # IQM of finals {1, 0.5} x 3 and {0.5, 0} x 3
    assert (
        aggregate.startswith("`")
        and f"report.py --bootstrap 200 --sweep {sweep} --out {out}`" in aggregate
    )
    assert "12 runs; 1 unfinished left out: Fast/task-a/seed9" in aggregate.splitlines()[0]
    improvement = (out / "probability_of_improvement.md").read_text()
    assert (
        "| Fast | - | 1.00 [1.00, 1.00] |" in improvement
        and "| Slow w/ Data | 0.00 [0.00, 0.00] | - |" in improvement
    )
    assert (out / "task-a.png").stat().st_size > 1000 and (
        out / "performance_profile.png"
    ).stat().st_size > 1000
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 3 * 7
    assert (
        "Fast,task-a,2,6000,1.0,0.75" in rows
        and "Fast,task-b,2,6000,0.5," in rows
        and "Slow w/ Data,task-a,1,6000,0.5," in rows
    )
    # coverage where every run logged it: the last logged values' mean over seeds (Slow: 0.2, 0.8 / 6 and 0.2)
    coverage = (out / "coverage.md").read_text()
    assert "| task-a | 0.50 [" in coverage and "| 0.18 [" in coverage and "| task-b" not in coverage
    assert "Left out, as some of their runs logged no coverage: task-b." in coverage
    assert (out / "task-a_coverage.png").stat().st_size > 1000 and not (
        out / "task-b_coverage.png"
    ).exists()
    # the committed summary.csv alone gives the same aggregates as the runs
    again = tmp_path / "again"
    subprocess.run(
        [*report, "--summary", str(out / "summary.csv"), "--out", str(again)],
        check=True,
        capture_output=True,
    )
    for name in ("aggregate.md", "probability_of_improvement.md"):
        assert (again / name).read_text().split("\n", 1)[1] == (out / name).read_text().split(
            "\n", 1
        )[1]


def test_a_report_into_an_earlier_reports_folder_leaves_none_of_its_stale_outputs(tmp_path):
    report = [sys.executable, str(REPO / "tools" / "report.py"), "--bootstrap", "50"]
    out, user_file = tmp_path / "out", tmp_path / "out" / "notes_coverage.png"

    # partly: seed 0 of the other tasks logs coverage
    def sweep_and_report(name, tasks, coverage_in, partly):
        for task in tasks:
            for seed in (0, 1):
                logs = task in coverage_in or (partly and seed == 0)
                folder = tmp_path / name / "M" / task / f"seed{seed}"
                write_fake_run(folder, [0, 1], 1000, coverage=[0, 0.5] if logs else None)
        subprocess.run(
            [*report, "--sweep", str(tmp_path / name), "--out", str(out)],
            check=True,
            capture_output=True,
        )

    sweep_and_report("first", ("task-a", "task-b"), ("task-a", "task-b"), partly=False)
    # a file of the user's, named as a report might name one
    user_file.write_bytes(b"not the report's")
    sweep_and_report("second", ("task-b",), (), partly=True)
    assert {path.name for path in out.glob("*.png")} == {
        "task-b.png",
        "performance_profile.png",
        "notes_coverage.png",
    }
    assert user_file.read_bytes() == b"not the report's"
    # rewritten: it names the task left out, and has no table
    coverage = (out / "coverage.md").read_text()
    assert (
        "Left out, as some of their runs logged no coverage: task-b." in coverage
        and "| task-a" not in coverage
    )
    assert "No task has coverage in every run." in coverage
    # no run logs coverage: no coverage.md at all
    sweep_and_report("third", ("task-b",), (), partly=False)
    assert not (out / "coverage.md").exists() and (out / "task-b.png").exists()


def test_a_report_with_an_earlier_reports_runs_is_the_report_of_all_of_them(tmp_path):
    """More seeds for a sweep whose first runs' folders are gone: its earlier report's runs.csv and summary.csv stand
    in for them, and give what the runs themselves give."""
    report = [sys.executable, str(REPO / "tools" / "report.py"), "--bootstrap", "100"]
    runs = {  # (method, seed): eval successes at env steps 0..3000, first goal (None: never), coverage
        ("A", 1): ([0, 0.2, 0.7, 1.0], 900, [0, 0.3, 0.6, 0.9]),
        ("A", 2): ([0, 0, 0.5, 0.8], 1900, [0, 0.2, 0.5, 0.7]),
        ("B", 1): ([0, 0, 0, 0.1], None, [0, 0.1, 0.2, 0.2]),
        ("B", 2): ([0, 0, 0.3, 0.2], 2500, [0, 0.1, 0.3, 0.4]),
        ("A", 3): ([0, 0.6, 0.9, 1.0], 700, [0, 0.4, 0.8, 1.0]),
        ("B", 3): ([0, 0.1, 0.1, 0.5], 2100, [0, 0.2, 0.2, 0.5]),
    }
    for (method, seed), (success, goal, coverage) in runs.items():
        for sweep in ("all", "first" if seed < 3 else "more"):
            # "open" is no maze: no coverage
            for task, its_coverage in (("maze", coverage), ("open", None)):
                folder = tmp_path / sweep / method / task / f"seed{seed}"
                write_fake_run(folder, success, goal, coverage=its_coverage)
    for sweep, extra in [
        ("all", []),
        ("first", []),
        ("more", ["--earlier", str(tmp_path / "out_first")]),
    ]:
        out = ["--out", str(tmp_path / f"out_{sweep}")]
        subprocess.run(
            [*report, "--sweep", str(tmp_path / sweep), *out, *extra],
            check=True,
            capture_output=True,
        )
    whole, joined = tmp_path / "out_all", tmp_path / "out_more"
    for name in ("summary.csv", "runs.csv"):
        assert sorted((joined / name).read_text().splitlines()) == sorted(
            (whole / name).read_text().splitlines()
        )
    for name in ("first_goal.md", "coverage.md", "aggregate.md", "probability_of_improvement.md"):
        # the same tables; only the status line differs, which names where the runs came from
        assert (joined / name).read_text().split("\n", 1)[1] == (whole / name).read_text().split(
            "\n", 1
        )[1]
    status = f"12 runs; code: as in {tmp_path}/out_first/first_goal.md (8 runs)"
    assert status in (joined / "first_goal.md").read_text()
    # a committed report of a sweep that logged no coverage (its runs.csv has no coverage column) reads back unchanged
    committed = REPO / "docs" / "results" / "matmul_precision_check"
    rebuilt = [
        "--sweep",
        str(tmp_path / "none"),
        "--earlier",
        str(committed),
        "--out",
        str(tmp_path / "rebuilt"),
    ]
    subprocess.run([*report, "--bootstrap", "2000", *rebuilt], check=True, capture_output=True)

    def table_rows(path):  # the committed file's text above its table is an older report's wording
        return [
            line
            for line in path.read_text().split("\n\nWelch")[0].splitlines()
            if line.startswith("|")
        ]

    assert table_rows(tmp_path / "rebuilt" / "first_goal.md") == table_rows(
        committed / "first_goal.md"
    )
    # a run in two places (the sweep and an earlier report, or two earlier reports), or an earlier report that this one
    # would overwrite: refused, naming both places, and nothing written
    first = str(tmp_path / "out_first")
    for extra, message in [(["--sweep", str(tmp_path / "all")], f"A on maze, seed 1, is in {tmp_path / 'all'} and in"),
                           ([first], f"A on maze, seed 1, is in {first} and in {first}"),  # --earlier first first
                           (["--out", first], "it is the --out folder")]:  # fmt: skip
        before = sorted(path.stat().st_mtime for path in (tmp_path / "out_first").iterdir())
        command = [
            *report,
            "--sweep",
            str(tmp_path / "more"),
            "--out",
            str(tmp_path / "refused"),
            "--earlier",
            first,
        ]
        refused = subprocess.run([*command, *extra], capture_output=True, text=True)
        assert (
            refused.returncode != 0
            and message in refused.stderr
            and "Traceback" not in refused.stderr
        )
        assert not (tmp_path / "refused").exists()
        assert sorted(path.stat().st_mtime for path in (tmp_path / "out_first").iterdir()) == before


def write_summary(path, rows):
    header = "method,task,seed,final_success,mean_success,first_goal_env_step,env_steps"
    path.write_text(
        "\n".join([header, *(f"{m},{t},{s},{final},{final / 2},,1000" for m, t, s, final in rows)])
        + "\n"
    )


def test_report_rebuilds_the_aggregates_from_a_summary(tmp_path):
    # B's task-b lacks seed 3, and its rows are out of seed order: each task keeps its seeds 1 and 2
    rows = [("A", "task-a", s, 1.0) for s in (1, 2, 3)] + [
        ("A", "task-b", s, v) for s, v in ((1, 0.5), (2, 0.5), (3, 0.0))
    ]
    rows += [("B", "task-a", 3, 1.0), ("B", "task-a", 1, 0.2), ("B", "task-a", 2, 0.4)]
    rows += [("B", "task-b", 2, 0.8), ("B", "task-b", 1, 0.6)]
    write_summary(tmp_path / "summary.csv", rows)
    out = tmp_path / "out"
    command = [sys.executable, str(REPO / "tools" / "report.py"), "--summary", str(tmp_path / "summary.csv"), "--out",
               str(out), "--bootstrap", "100"]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert sorted(path.name for path in out.iterdir()) == [
        "aggregate.md",
        "performance_profile.png",
        "probability_of_improvement.md",
    ]
    aggregate = (out / "aggregate.md").read_text()
    assert aggregate.splitlines()[0] == f"`{shlex.join(['python', *command[1:]])}`: 11 runs."
    assert (
        "B has uneven seeds per task (task-a 3, task-b 2): each task is scored on its 2 lowest-numbered seeds."
        in aggregate
    )
    # IQMs (not means): A of {1, 1, 1, 0.5, 0.5, 0}; B of {0.2, 0.4, 0.6, 0.8} (0.6 if B's seed 3 on task-a, 1.0, were kept)
    assert "| A | 0.75 [" in aggregate and "| 0.38 [" in aggregate and "| 6 |" in aggregate
    assert "| B | 0.50 [" in aggregate and "| 0.25 [" in aggregate and "| 4 |" in aggregate
    # A beats B's seeds 1 and 2 on task-a and loses to them on task-b: 1/2 (3/8 if B kept seed 3, 1.0, for seed 2)
    improvement = (out / "probability_of_improvement.md").read_text()
    assert "| P(row > column) | A | B |" in improvement and "| A | - | 0.50 [" in improvement
    assert (out / "performance_profile.png").stat().st_size > 1000
    broken = tmp_path / "broken.csv"
    broken.write_text("method,task,seed,final_success\nA,task-a,1,1.0\n")
    result = subprocess.run(
        [*command[:3], str(broken), "--out", str(tmp_path / "none")], capture_output=True, text=True
    )
    assert result.returncode == 1 and result.stderr.strip().splitlines() == [
        f"error: {broken} lacks the column(s) mean_success, first_goal_env_step, env_steps: not a summary.csv of this report"
    ]
    assert not (tmp_path / "none").exists()


def test_stratified_bootstrap_resamples_within_tasks():
    report = load_tool("report")
    point, interval = report.interval_estimates(
        {"m": np.stack([np.ones(5), np.zeros(5)], 1)}, report.iqm, 200, 0
    )
    # each task keeps its 5 seeds
    assert point["m"].tolist() == [0.5] and interval["m"].ravel().tolist() == [0.5, 0.5]
    point, interval = report.interval_estimates(
        {"m": np.array([[0.0, 1.0, 0.5, 0.2]]).T}, report.iqm, 500, 0
    )
    assert interval["m"][0, 0] < point["m"][0] < interval["m"][1, 0]
    assert report.iqm(np.array([[0, 1, 2, 3, 4, 5, 6, 100]]).T).tolist() == [np.mean([2, 3, 4, 5])]
    scores = {"m": np.random.default_rng(0).random((10, 3))}
    first, again, other = (
        report.interval_estimates(scores, report.iqm, 300, seed)[1]["m"] for seed in (0, 0, 1)
    )
    # --seed fixes the resamples
    assert np.array_equal(first, again) and not np.array_equal(first, other)


def test_report_probability_of_improvement_over_the_shared_tasks():
    report = load_tool("report")
    # every run of one above every run of the other; seed counts may differ
    better, worse = [0.6, 0.7, 0.8], [0.1, 0.3]
    scores = {
        "A": {"t1": better, "t2": better},
        "B": {"t1": worse, "t2": worse},
        "C": {"t1": better, "t3": worse},
    }
    estimates = report.probabilities_of_improvement(scores, 200, 0)
    assert estimates["A", "B"] == (1.0, 1.0, 1.0) and estimates["B", "A"] == (0.0, 0.0, 0.0)
    # A and C share only t1, where they score alike: a tie is 1/2
    assert estimates["A", "C"][0] == 0.5 and estimates["C", "B"] == (1.0, 1.0, 1.0)
    p, low, high = report.probabilities_of_improvement(
        {"A": {"t": better}, "B": {"t": [0.65, 0.75]}}, 500, 0
    )["A", "B"]
    assert p == pytest.approx(3 / 6) and low < p < high
    assert ("B", "B") not in estimates and len(estimates) == 6


def test_seeds_are_aligned_by_env_step_not_by_index():
    report = load_tool("report")

    # a skill method's evals land a few steps past each multiple of 1000; seed 2 lacks the one near 2000
    def run(seed, steps, success):
        return {
            "method": "S",
            "task": "t",
            "seed": seed,
            "steps": np.array(steps),
            "success": np.array(success),
        }

    runs = [
        run(1, [0, 1002, 2001, 3003], [0, 0.1, 0.2, 0.3]),
        run(2, [0, 1000, 3001], [0, 0.5, 0.9]),
    ]
    steps, success = report.align_seeds(runs)
    assert steps.tolist() == [0, 1001, 3002] and success.tolist() == [[0, 0.1, 0.3], [0, 0.5, 0.9]]
    # a final eval off the grid (total 10,000 steps, evals every 3,000) keeps its own point
    steps, success = report.align_seeds(
        [run(1, [0, 3000, 6000, 9000, 10000], [0, 0.1, 0.2, 0.3, 0.4])] * 2
    )
    assert steps.tolist() == [0, 3000, 6000, 9000, 10000] and success[1].tolist() == [
        0,
        0.1,
        0.2,
        0.3,
        0.4,
    ]


def test_identical_censored_samples_tie_with_the_best():
    report = load_tool("report")
    # no spread: Welch's t-test is undefined (nan)
    censored = np.array([50_000.0, 50_000.0, 50_000.0])
    assert not report.differs(censored, censored.copy())
    assert report.differs(censored, np.array([1_000.0, 1_000.0, 1_000.0]))
    assert report.differs(
        np.array([5_000.0, 5_100.0, 5_200.0]), np.array([1_000.0, 1_100.0, 1_200.0])
    )
    assert not report.differs(
        np.array([1_000.0, 9_000.0, 5_000.0]), np.array([2_000.0, 8_000.0, 4_000.0])
    )
    # one seed each: equal values tie, others differ; one seed against a spread cannot be tested
    assert not report.differs(np.array([800.0]), np.array([800.0]))
    assert report.differs(np.array([700.0]), np.array([800.0]))
    assert report.differs(np.array([5_000.0]), np.array([1_000.0, 9_000.0]))
    # a row where every method's only seed never reached the goal: all tie, so all are bold
    never = {(m, "t"): [{"first_goal": None, "length": 800}] for m in ("A", "B")}
    rng = np.random.default_rng(0)
    row = report.first_goal_table(never, ["A", "B"], ["t"], 100, rng)[-1]
    assert row == "| t | **>800 [800, 800]** | **>800 [800, 800]** |"


def test_a_run_too_short_to_have_reached_the_goal_is_not_ranked():
    report = load_tool("report")

    def runs(method, *first_goals, length=150_000):
        return [{"first_goal": goal, "length": length} for goal in first_goals]

    rng = np.random.default_rng(0)
    # B never: 150k, a bound
    finished = {("A", "t"): runs("A", 30_000, 32_000), ("B", "t"): runs("B", None, None)}
    row = report.first_goal_table(finished, ["A", "B"], ["t"], 100, rng)[-1]
    assert row.startswith("| t | **31,000 [") and "| >150,000 [150,000, 150,000] |" in row
    # B still running at 15k env steps without a goal: it may yet beat A or not, so the row ranks nobody
    running = {
        ("A", "t"): runs("A", 30_000, 32_000),
        ("B", "t"): runs("B", None, None, length=15_000),
    }
    row = report.first_goal_table(running, ["A", "B"], ["t"], 100, rng)[-1]
    assert "**" not in row and ">15,000" in row


def import_probe():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "hilp_skill_probe", REPO / "benchmark" / "hilp_skill_probe.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_hilp_probe_maze_distances():
    probe = import_probe()
    task = tasks.TASKS["pointmaze-umaze-v2"]
    distance = probe.cell_distances(task.maze_map, (1, 1))
    assert distance[(1, 3)] == 2 and distance[(3, 1)] == 6  # around the U, not through its wall
    assert len(distance) == sum(cell != 1 for row in task.maze_map for cell in row)


@pytest.mark.parametrize("sample", [False, True])
def test_hilp_probe_zero_shot_steers_by_phi_of_goal_minus_phi_of_state(sample):
    import torch

    probe = import_probe()
    # the goal lies left of the start at x > 0: a rule that ignored phi(s) (z = unit(phi(g))) would steer into the wall
    corridor = ((1,) * 6, (1, 0, 0, "g", "r", 1), (1,) * 6)
    task = tasks.Task("corridor", "pointmaze", "PointMaze_UMaze-v3", 100, None, corridor)

    # phi = xy and the skill executed as the action: reaches the goal of an open corridor
    class StraightToGoal:
        def __init__(self):
            self.seen = []

        def represent(self, obs):
            self.seen.extend(obs.tolist())
            return obs[..., :2]

        def actor(self, obs, skill):
            return skill, None

        def act(self, obs, skill, generator=None):
            return skill

    class Still(StraightToGoal):
        def actor(self, obs, skill):
            return torch.zeros_like(skill), None

        def act(self, obs, skill, generator=None):
            return torch.zeros_like(skill)

    steering = StraightToGoal()
    assert probe.zero_shot_probe(steering, task, num_episodes=3, seed=0, sample=sample) == 1.0
    assert probe.zero_shot_probe(Still(), task, num_episodes=3, seed=0, sample=sample) == 0.0
    env = tasks.make_env(task, eval_env=True)  # each episode's goal, read after its own reset
    for episode in range(3):
        env.reset(seed=tasks.episode_seed(0, episode))
        goal = np.float32([*env.unwrapped.goal, 0.0, 0.0]).tolist()
        assert goal in steering.seen, f"episode {episode} did not steer to its own goal"


def test_hilp_probe_end_to_end(datasets, tmp_path):
    data = ["--dataset-id", datasets["pointmaze_id"]]
    subprocess.run([sys.executable, str(REPO / "hilp_offline.py"), "--env", "pointmaze-umaze-v2", *data, "--offline-steps",
                    "40", "--hilp-batch-size", "64", "--hilp-hidden-dim", "16", "--total-timesteps", "0"], check=True,
                   cwd=tmp_path, capture_output=True)  # fmt: skip
    (skills,) = tmp_path.glob("runs/*/skills.pt")
    probe, out = (
        [sys.executable, str(REPO / "benchmark" / "hilp_skill_probe.py")],
        tmp_path / "probe.md",
    )
    subprocess.run([*probe, "--env", "pointmaze-umaze-v2", *data, "--skill-checkpoints", str(skills), "--num-pairs", "300",
                    "--num-episodes", "1", "--out", str(out)], check=True, cwd=tmp_path, capture_output=True)  # fmt: skip
    rows = [
        line.split("|")[1:-1]
        for line in out.read_text().splitlines()
        if line.startswith("| ") and "---" not in line
    ]
    assert [row[0].strip() for row in rows[1:]] == ["untrained", str(skills)]
    assert all(
        -1 <= float(row[1]) <= 1 and all(0 <= float(x) <= 1 for x in row[2:]) for row in rows[1:]
    )
    wrong_maze = subprocess.run(
        [*probe, "--env", "pointmaze-medium-v2", *data, "--skill-checkpoints", str(skills)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert wrong_maze.returncode == 2 and "another maze" in wrong_maze.stderr


def test_constant_push_reaches_a_goal_straight_ahead_and_not_one_behind():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "constant_push", REPO / "benchmark" / "constant_push.py"
    )
    constant_push = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(constant_push)
    task = tasks.TASKS["pointmaze-tiny-v0"]  # the goal is the cell right of the start
    reached = constant_push.push(task, np.array([1.0, 0.0], np.float32), seed=0)
    assert reached is not None and 1 < reached < task.max_episode_steps
    # into the wall behind
    assert constant_push.push(task, np.array([-1.0, 0.0], np.float32), seed=0) is None
    # across the corridor
    assert constant_push.push(task, np.array([0.0, 1.0], np.float32), seed=0) is None


def test_plot_runs_refuses_a_group_of_two_scripts_and_writes_nothing(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    for name, script in (("a__try1__1", "supe.py"), ("b__try1__1", "explore_baseline.py")):
        writer = SummaryWriter(str(tmp_path / "runs" / name))
        writer.add_scalar("eval/success_rate", 0.5, 100)
        writer.close()
        (tmp_path / "runs" / name / "command.txt").write_text(f"python {script} --exp-name try1\n")
    plot = [
        sys.executable,
        str(REPO / "tools" / "plot_runs.py"),
        "--out",
        str(tmp_path / "out" / "plot"),
    ]
    mixed = subprocess.run(
        [*plot, "--groups", f"SUPE={tmp_path}/runs/*try1*"], capture_output=True, text=True
    )
    assert (
        mixed.returncode == 2 and "matches runs of explore_baseline.py and supe.py" in mixed.stderr
    )
    for groups in (["SUPE"], [f"SUPE={tmp_path}/nothing*"]):
        bad = subprocess.run([*plot, "--groups", *groups], capture_output=True, text=True)
        assert (
            bad.returncode == 2
            and bad.stderr.startswith("error: ")
            and "Traceback" not in bad.stderr
        )
    assert not (tmp_path / "out").exists()
    one = subprocess.run(
        [*plot, "--groups", f"SUPE={tmp_path}/runs/a*"], capture_output=True, text=True
    )
    assert one.returncode == 0 and (tmp_path / "out" / "plot.png").exists(), one.stderr


PROGRAMS = sorted(
    str(path.relative_to(REPO)) for path in [*REPO.glob("tools/*.py"), *REPO.glob("benchmark/*.py")]
)


@pytest.mark.parametrize("program", PROGRAMS)
def test_every_tool_refuses_an_unknown_flag_in_its_own_words_and_writes_nothing(program, tmp_path):
    # the JAX workers stop earlier, at the missing JAX venv (flax is not installed here)
    result = subprocess.run([sys.executable, str(REPO / program), "--no-such-flag"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)  # fmt: skip
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and "Adroit" not in result.stderr + result.stdout
    assert list(tmp_path.iterdir()) == []


# the settings the sweep scripts read: a developer's exported ones must not change what the tests below check
SWEEP_SETTINGS = (
    "MAZE GOAL TASKS WORKERS HILP STEPS OFFLINE_STEPS HILP_STEPS SEEDS TASK DATA EPISODES EARLIER"
)


def run_sweep_script(script, tmp_path, variables):
    """Run benchmark/<script> with every output folder in tmp_path; on a timeout its whole process group is killed,
    so a refusal that regressed leaves no data generator running."""
    folders = {name: str(tmp_path / name) for name in ("OUT", "SKILLS_DIR", "HILP_DIR", "RESULTS")}
    folders |= {"DATA_DIR": str(tmp_path / "data"), "MINARI_DATASETS_PATH": str(tmp_path / "data")}
    inherited = {k: v for k, v in os.environ.items() if k not in SWEEP_SETTINGS.split()}
    process = subprocess.Popen(
        ["bash", str(REPO / "benchmark" / script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**inherited, **folders, **variables},
    )
    try:
        _, stderr = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        pytest.fail(f"benchmark/{script} with {variables} did not stop within 60 s")
    return process.returncode, stderr.strip().splitlines()


@pytest.mark.parametrize(
    "script, variables, message",
    [
        ("antmaze_cpu.sh", {"MAZE": "huge"}, "MAZE=huge is not a maze with AntMaze data"),
        ("antmaze_cpu.sh", {"WORKERS": "3"}, "WORKERS=3 must be 1 or 2"),
        ("cube_cpu.sh", {"HILP": "yes"}, "HILP=yes must be 0 or 1"),
        ("cube_cpu.sh", {"WORKERS": "0"}, "WORKERS=0 must be 1 or 2"),
        ("antmaze_cpu_8seeds.sh", {"STEPS": "1000"}, "would pool with seeds 1-3"),
    ],
)
def test_a_sweep_script_refuses_a_bad_setting_in_one_line_before_it_makes_anything(
    script, variables, message, tmp_path
):
    returncode, lines = run_sweep_script(script, tmp_path, variables)
    assert returncode == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert list(tmp_path.iterdir()) == []


SKILLS_FOLDERS = [
    ("cube_cpu.sh", "SKILLS_DIR"),
    ("cube_cpu.sh", "HILP_DIR"),
    ("antmaze_cpu.sh", "SKILLS_DIR"),
]


@pytest.mark.parametrize("script, kind", SKILLS_FOLDERS)
def test_a_sweep_script_refuses_skills_pretrained_for_other_steps(script, kind, tmp_path):
    # skills left by a smoke run (20 pretraining steps) must not join a sweep of 50,000-step skills
    import torch

    (tmp_path / kind / "seed1").mkdir(parents=True)
    torch.save({"args": {"offline_steps": 20}}, tmp_path / kind / "seed1" / "skills.pt")
    variables = {"SEEDS": "1", "HILP": "1" if kind == "HILP_DIR" else "0"}
    returncode, lines = run_sweep_script(script, tmp_path, variables)
    assert (
        returncode != 0
        and lines[-1].startswith("error: ")
        and "pretrained for 20 steps" in lines[-1]
    )
    assert sorted(path.name for path in tmp_path.iterdir()) == [kind]  # no data, no run


# every tool with an output path flag, an Args field `out` or `out_dir` (the dataset makers check theirs in their own
# words)
WRITERS = [p for p in PROGRAMS if re.search(r"^    out(_dir)?: ", (REPO / p).read_text(), re.M)]
OUTPUT_FLAGS = {p: "--out-dir" if p.endswith("train_ant_expert.py") else "--out" for p in WRITERS}


@pytest.mark.parametrize("program", sorted(OUTPUT_FLAGS))
def test_every_tool_refuses_an_output_it_cannot_write_before_it_starts(program, tmp_path):
    # a path below a file cannot be made, not even by root: the tool must say so at once, not after its work
    (tmp_path / "a_file").write_text("")
    out = tmp_path / "a_file" / "out"
    required = (
        ["--skill-checkpoints", "skills.pt"] if program.endswith("hilp_skill_probe.py") else []
    )
    command = [sys.executable, str(REPO / program), *required, OUTPUT_FLAGS[program], str(out)]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert (
        lines[-1]
        == f"error: --{OUTPUT_FLAGS[program][2:]} {out} cannot be written: {tmp_path / 'a_file'} is not a writable folder"
    )
    assert [path.name for path in tmp_path.iterdir()] == ["a_file"]
