"""Bad input is refused with one line and exit code 2, before anything is written; no run writes into another's folder.

The rule is tested by class: every numeric flag of every script against its declared range, every file the user hands
in (run checkpoint, skills.pt, dataset file) against the kinds it could be confused with, and the run folder.
"""

import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
import typing
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import REPO, TIMING_TAGS, import_script, only_run, read_scalars, run_script

import experiment  # noqa: E402  (the repository is on sys.path via conftest)
import tasks  # noqa: E402

SCRIPTS = {
    name: import_script(name)
    for name in ("explore_baseline", "supe", "online_traj_skill", "hilp_offline")
}


def intervals(module):
    """field -> the interval its flag must lie in: the script's FLAG_RANGES and the common ones."""
    ranges = [*experiment.COMMON_FLAG_RANGES.items(), *module.FLAG_RANGES.items()]
    return {field: interval for interval, fields in ranges for field in fields.split()}


def numeric_fields(module):
    numeric = {int, float, typing.Optional[int], typing.Optional[float]}
    return [field.name for field in dataclasses.fields(module.Args) if field.type in numeric]


def values_outside(interval, integer):
    """The nearest values just outside an interval such as "[1, inf)" or "(0, 1]", and NaN for float flags."""
    low, high = (float(bound) for bound in interval[1:-1].split(","))
    values = [] if integer else [math.nan]
    if not math.isinf(low):
        values.append(low - 1 if interval[0] == "[" else low)
    if not math.isinf(high):
        values.append(high + 1 if interval[-1] == "]" else high)
    return [int(value) for value in values] if integer else values


def refusal(capsys, call):
    """The exit code and stderr of a call that should fail; one line, no traceback."""
    with pytest.raises(SystemExit) as exit_info:
        call()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return exit_info.value.code, err


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_numeric_flag_has_a_range_and_the_same_one_everywhere(name):
    module = SCRIPTS[name]
    assert sorted(intervals(module)) == sorted(numeric_fields(module))
    for other in SCRIPTS.values():
        for field in set(intervals(module)) & set(intervals(other)):
            assert intervals(module)[field] == intervals(other)[field], field


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_numeric_flag_outside_its_range_is_refused_by_name(name, capsys):
    module = SCRIPTS[name]
    experiment.check_flags(module.Args(), module.FLAG_RANGES)  # the defaults pass
    # no cross-check
    base = module.Args(**({"offline_ratio": 0.0} if "offline_ratio" in intervals(module) else {}))
    for field, interval in intervals(module).items():
        integer = int in typing.get_args(module.Args.__dataclass_fields__[field].type) or (
            module.Args.__dataclass_fields__[field].type is int
        )
        low = float(interval[1:-1].split(",")[0])
        if interval[0] == "[":  # the lowest allowed value is allowed
            experiment.check_flags(
                dataclasses.replace(base, **{field: int(low) if integer else low}),
                {interval: field},
            )
        for value in values_outside(interval, integer):
            args = dataclasses.replace(module.Args(), **{field: value})
            code, err = refusal(capsys, lambda: experiment.check_flags(args, module.FLAG_RANGES))
            assert (
                code == 2 and f"--{field.replace('_', '-')} {value}" in err and interval in err
            ), err


def test_flag_combinations_that_mean_nothing_are_refused(capsys):
    supe = SCRIPTS["supe"]
    cases = [
        (dict(num_qs=2, num_min_qs=3), "--num-min-qs 3 exceeds --num-qs 2"),
        (dict(batch_size=4, offline_ratio=0.1), "leaves no offline or no online row"),
        (dict(batch_size=4, offline_ratio=0.9), "leaves no offline or no online row"),
        (dict(dataset_id="a/b-v0", dataset_path="x.npz"), "pass one"),
        (dict(exp_name="a/b"), "--exp-name 'a/b' must be a plain name"),
    ]
    for changes, message in cases:
        args = dataclasses.replace(supe.Args(), **changes)
        code, err = refusal(capsys, lambda: experiment.check_flags(args, supe.FLAG_RANGES))
        assert code == 2 and message in err, err


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_a_refused_start_leaves_no_run_folder(name, tmp_path):
    for flags in (["--eval-frequency", 0], ["--dataset-id", "local/none/missing-v0"]):
        result = run_script(
            f"{name}.py", "--env", "antmaze-tiny-v0", *flags, cwd=tmp_path, check=False
        )
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        assert not (tmp_path / "runs").exists(), flags
    assert "tools/make_maze_dataset.py" in result.stderr  # a local/ id is made, not downloaded


def test_a_checkpoint_is_resumed_only_by_the_script_that_wrote_it(tmp_path, capsys, monkeypatch):
    supe = SCRIPTS["supe"]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "run-a").mkdir(parents=True)
    path = str(tmp_path / "runs" / "run-a" / "checkpoint.pt")
    state = {
        "script": "supe.py",
        "args": vars(supe.Args()),
        "run_name": "run-a",
        "phase": "online",
        "global_step": 0,
    }
    experiment.save_checkpoint(path, state)
    assert experiment.load_checkpoint(path, "supe.py", supe.Args())["run_name"] == "run-a"
    code, err = refusal(
        capsys, lambda: experiment.load_checkpoint(path, "online_traj_skill.py", supe.Args())
    )
    assert code == 2 and "written by supe.py, not by online_traj_skill.py" in err
    experiment.save_checkpoint(path, {**state, "format": 1})  # an older layout
    assert (
        "has format 1"
        in refusal(capsys, lambda: experiment.load_checkpoint(path, "supe.py", supe.Args()))[1]
    )
    experiment.save_checkpoint(path, {**state, "args": vars(supe.Args(seed=7, gamma=0.9))})
    err = refusal(capsys, lambda: experiment.load_checkpoint(path, "supe.py", supe.Args()))[1]
    assert "seed 7 (this run: 1); gamma 0.9 (this run: 0.99)" in err  # every field at once
    # a copy of the run's folder elsewhere must not write into the folder of the same name here
    (tmp_path / "elsewhere" / "runs" / "run-a").mkdir(parents=True)
    copy = str(tmp_path / "elsewhere" / "runs" / "run-a" / "checkpoint.pt")
    experiment.save_checkpoint(copy, state)
    err = refusal(capsys, lambda: experiment.load_checkpoint(copy, "supe.py", supe.Args()))[1]
    assert "another copy of the checkpoint's run" in err


class RunsCode:
    """What a hand-crafted checkpoint could pickle: unpickling it calls os.system."""

    def __reduce__(self):
        return (os.system, ("touch ran-code",))


def test_a_checkpoint_that_would_run_code_is_refused_unread(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "checkpoint.pt"
    torch.save(
        {
            "script": "supe.py",
            "format": experiment.CHECKPOINT_FORMAT,
            "run_name": "x",
            "payload": RunsCode(),
        },
        path,
    )
    code, err = refusal(
        capsys, lambda: experiment.load_checkpoint(str(path), "supe.py", SCRIPTS["supe"].Args())
    )
    assert (
        code == 2 and "cannot read checkpoint" in err and "refuses anything that holds code" in err
    )
    vae = SCRIPTS["supe"].SkillVAE(4, 2, 8, 8, 4)
    assert (
        "is not a skills.pt"
        in refusal(capsys, lambda: experiment.load_skills(str(path), vae, "trajectory-VAE", {}))[1]
    )
    assert not (tmp_path / "ran-code").exists()


def test_the_numpy_generator_state_survives_the_safe_loader(tmp_path):
    np.random.seed(3)
    np.random.standard_normal()  # a cached Gaussian is part of the state
    torch.save(experiment.numpy_rng_state(), tmp_path / "rng.pt")
    expected = np.random.standard_normal(5)
    experiment.set_numpy_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True))
    assert np.array_equal(np.random.standard_normal(5), expected)


def test_the_wrong_kind_of_file_is_named(tmp_path, capsys, monkeypatch):
    supe = SCRIPTS["supe"]
    monkeypatch.chdir(tmp_path)
    skills = tmp_path / "skills.pt"
    experiment.save_skills(
        str(skills), "HILP", {"skill_dim": 8}, SCRIPTS["hilp_offline"].Args(), torch.nn.Linear(2, 2)
    )
    capsys.readouterr()
    vae = supe.SkillVAE(4, 2, 8, 8, 4)
    assert (
        "holds HILP skills"
        in refusal(capsys, lambda: experiment.load_skills(str(skills), vae, "trajectory-VAE", {}))[
            1
        ]
    )
    err = refusal(capsys, lambda: experiment.load_checkpoint(str(skills), "supe.py", supe.Args()))[
        1
    ]
    assert "pass it as --skill-checkpoint" in err
    run_checkpoint = tmp_path / "checkpoint.pt"
    state = {
        "script": "supe.py",
        "args": {},
        "run_name": "x",
        "global_step": 0,
        "numpy_rng": experiment.numpy_rng_state(),
    }
    experiment.save_checkpoint(str(run_checkpoint), state)
    err = refusal(
        capsys, lambda: experiment.load_skills(str(run_checkpoint), vae, "trajectory-VAE", {})
    )[1]
    assert "is not a skills.pt" in err and "--resume" in err
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    err = refusal(
        capsys,
        lambda: experiment.load_checkpoint(str(tmp_path / "junk.pt"), "supe.py", supe.Args()),
    )[1]
    assert "cannot read checkpoint" in err


def test_malformed_dataset_files_are_refused(tmp_path, capsys):
    task = tasks.TASKS["antmaze-tiny-v0"]
    good = dict(
        observations=np.zeros((10, 29)),
        actions=np.zeros((10, 8)),
        rewards=np.zeros(10),
        terminals=np.zeros(10),
    )
    cases = [
        (dict(good, observations=np.zeros(10)), "must be (steps, size)"),
        (dict(good, rewards=np.zeros(9)), "differ in length"),
        (dict(good, timeouts=np.zeros(11)), "differ in length"),
        ({k: v for k, v in good.items() if k != "actions"}, "lacks the D4RL keys ['actions']"),
    ]
    for arrays, message in cases:
        np.savez(tmp_path / "data.npz", **arrays)
        code, err = refusal(capsys, lambda: tasks._read_d4rl_file(task, str(tmp_path / "data.npz")))
        assert code == 2 and message in err, err


def test_a_new_run_never_writes_into_an_existing_folder(tmp_path, capsys, monkeypatch):
    args = SCRIPTS["explore_baseline"].Args()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "taken").mkdir(parents=True)
    assert (
        "exists already"
        in refusal(capsys, lambda: experiment.open_run(args, "taken", False, None, "cpu"))[1]
    )
    (tmp_path / "blocked").mkdir()
    monkeypatch.chdir(tmp_path / "blocked")
    Path("runs").write_text("a file where the runs folder should be")
    assert (
        "cannot create the run folder"
        in refusal(capsys, lambda: experiment.open_run(args, "new", False, None, "cpu"))[1]
    )


def test_the_dataset_generator_refuses_bad_input_before_collecting(tmp_path):
    cases = [
        (["--env", "kitchen-mixed-v0"], "is not a maze task"),
        (["--env", "pointmaze-umaze-v2", "--num-steps", 0], "--num-steps 0 must be >= 1"),
        (["--env", "pointmaze-umaze-v2", "--action-noise", "nan"], "--action-noise nan"),
    ]
    for flags, message in cases:
        result = run_script("tools/make_maze_dataset.py", *flags, cwd=tmp_path, check=False)
        assert (
            result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr
        ), result.stderr
    blocked = tmp_path / "file"
    blocked.write_text("")
    result = subprocess.run(
        [
            sys.executable,
            str(REPO / "tools/make_maze_dataset.py"),
            "--env",
            "pointmaze-umaze-v2",
            "--num-steps",
            "10",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "MINARI_DATASETS_PATH": str(blocked / "datasets")},
    )
    assert result.returncode == 2 and "cannot write datasets under" in result.stderr, result.stderr


def test_a_run_killed_after_its_checkpoint_resumes_to_the_same_history(datasets, tmp_path):
    """kill -9 a real run once its checkpoint exists, resume it in its folder: every logged scalar (step and value) is
    what the uninterrupted run logged."""
    args = ["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], "--total-timesteps", 600,
            "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 2, "--num-qs", 2,
            "--eval-frequency", 150, "--eval-episodes", 1, "--rnd-learning-starts", 150, "--rm-learning-starts", 150,
            "--checkpoint-frequency", 200]  # fmt: skip
    full = run_script("explore_baseline.py", *args, cwd=tmp_path / "full")
    assert "step 600/600" in full.stdout  # a run shorter than 1000 steps still prints its progress
    expected = {
        tag: v
        for tag, v in read_scalars(only_run(tmp_path / "full")).items()
        if tag not in TIMING_TAGS
    }
    cwd = tmp_path / "killed"
    cwd.mkdir()
    process = subprocess.Popen([sys.executable, str(REPO / "explore_baseline.py"), *map(str, args)], cwd=cwd,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    deadline = time.time() + 300
    while (
        not list(cwd.glob("runs/*/checkpoint.pt"))
        and time.time() < deadline
        and process.poll() is None
    ):
        time.sleep(0.05)
    time.sleep(0.5)  # let it run past the checkpoint, so the killed tail must be dropped
    assert process.poll() is None, "the run ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()
    run_dir = only_run(cwd)
    resumed = run_script(
        "explore_baseline.py", *args, "--resume", run_dir / "checkpoint.pt", cwd=cwd
    )
    assert "resumed" in resumed.stdout
    assert {
        tag: v for tag, v in read_scalars(run_dir).items() if tag not in TIMING_TAGS
    } == expected


def test_the_dataset_generator_writes_under_a_relative_datasets_path(tmp_path):
    # minari 0.5.4 doubles a relative MINARI_DATASETS_PATH when it writes the data file, after the whole collection
    result = subprocess.run(
        [
            sys.executable,
            str(REPO / "tools/make_maze_dataset.py"),
            "--env",
            "pointmaze-umaze-v2",
            "--num-steps",
            "200",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "MINARI_DATASETS_PATH": "relative/datasets"},
    )
    assert result.returncode == 0, result.stderr
    assert (
        tmp_path / "relative/datasets/local/pointmaze/umaze-planner-v0/data/main_data.hdf5"
    ).exists()
