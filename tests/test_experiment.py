"""The run module: progress that tells the truth, and interruptions that end in one line naming how to resume."""

import math
import os
import shlex
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest
import torch
from conftest import REPO, SKILL_TINY, sigint_as_in_a_terminal

import experiment  # noqa: E402  (the repository is on sys.path via conftest)


class Writer:
    def __init__(self):
        self.scalars = []

    def add_scalar(self, tag, value, step):
        self.scalars.append((tag, step))


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_progress_says_warm_up_then_takes_its_eta_from_the_learning_speed(capsys, monkeypatch):
    clock = Clock()
    monkeypatch.setattr(experiment.time, "time", clock)
    args = SimpleNamespace(total_timesteps=3000, learning_starts=1000)
    progress = experiment.Progress(Writer(), args, "run", 0)
    clock.now = 1.0  # the warm-up: 1,000 random steps in 1 s
    progress.log(999, 1000, {}, None, math.nan, None)
    assert "warm-up, learning from step 1000" in capsys.readouterr().out
    # the first update
    progress.log(1000, 1001, {"qf_loss": torch.tensor(0.5)}, None, math.nan, None)
    # learning: 1,000 steps in 100 s, so the last 1,000 take 100 s (the overall speed says 50 s)
    clock.now = 101.0
    progress.log(1999, 2000, {"qf_loss": torch.tensor(0.5)}, None, 0.5, None)
    assert "ETA 0.03 h" in capsys.readouterr().out
    assert ("losses/qf_loss", 2000) in progress.writer.scalars


def test_progress_names_an_overrun_and_a_run_that_never_learns(capsys):
    progress = experiment.Progress(
        Writer(), SimpleNamespace(total_timesteps=3000, learning_starts=100), "run", 0
    )
    progress.done(3003, 1.0, 1234, skill_horizon=4)
    assert (
        "done at env step 3003 (3 past --total-timesteps: the last skill's 4 steps run whole)"
        in capsys.readouterr().out
    )
    experiment.Progress(
        Writer(), SimpleNamespace(total_timesteps=500, learning_starts=500), "run", 0
    )
    assert "never learns" in capsys.readouterr().out


def test_a_loss_that_is_not_finite_stops_the_run_with_its_state_saved(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "run").mkdir(parents=True)
    progress = experiment.Progress(
        Writer(), SimpleNamespace(total_timesteps=3000, learning_starts=0), "run", 0
    )
    state = {"script": "supe.py", "run_name": "run", "global_step": 100}
    with pytest.raises(SystemExit) as stop:
        progress.log(
            99, 100, {"qf_loss": torch.tensor(float("nan"))}, lambda step: state, math.nan, None
        )
    assert (
        stop.value.code == 2 and "losses/qf_loss is nan at env step 100" in capsys.readouterr().err
    )
    assert (tmp_path / "runs" / "run" / "checkpoint_nonfinite.pt").exists()


TINY = [
    "--env",
    "antmaze-tiny-v0",
    "--batch-size",
    16,
    "--hidden-dim",
    16,
    "--num-qs",
    2,
    "--eval-episodes",
    1,
]
ONLINE = [*TINY, "--total-timesteps", 100_000, "--learning-starts", 100, "--eval-frequency", 50_000]
PRETRAINING = ["--env", "antmaze-tiny-v0", *SKILL_TINY, "--offline-steps", 100_000]
CASES = {  # script, flags, what the checkpoint's step counts, the signal
    "online": (
        "explore_baseline.py",
        [*ONLINE, "--checkpoint-frequency", 200],
        "env step",
        "SIGINT",
    ),
    "pretraining": (
        "supe.py",
        [*PRETRAINING, "--checkpoint-frequency", 20],
        "offline step",
        "SIGTERM",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_an_interrupted_run_ends_in_one_line_that_resumes_it(case, datasets, tmp_path):
    """Ctrl-C (SIGINT) or a scheduler's SIGTERM, in either phase: no traceback, one line naming the newest checkpoint
    and the command that resumes from it; that command resumes."""
    script, flags, unit, name = CASES[case]
    flags = [*map(str, flags), "--dataset-id", datasets["antmaze_id"]]
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    command = [sys.executable, str(REPO / script), *flags]
    process = subprocess.Popen(
        command,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=environment,
        preexec_fn=sigint_as_in_a_terminal,
    )
    deadline = time.time() + 300
    while (
        not list(tmp_path.glob("runs/*/checkpoint.pt"))
        and time.time() < deadline
        and process.poll() is None
    ):
        time.sleep(0.05)
    time.sleep(0.5)
    assert process.poll() is None, (
        f"the run ended before it could be interrupted: {process.communicate()[1]}"
    )
    process.send_signal(getattr(signal, name))
    _, err = process.communicate(timeout=120)
    assert process.returncode != 0 and "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith("interrupted:")]
    assert len(lines) == 1 and f"({unit} " in lines[0] and "resume with: python " in lines[0], err
    resume = shlex.split(lines[0].split("resume with: python ", 1)[1])
    assert (
        resume[:-2] == command[1:]
        and resume[-2] == "--resume"
        and resume[-1].endswith("checkpoint.pt")
    )
    process = subprocess.Popen(
        [sys.executable, *resume],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        text=True,
        env={**environment, "PYTHONUNBUFFERED": "1"},
    )
    try:
        first_line = process.stdout.readline()
        while first_line and "resumed" not in first_line:
            first_line = process.stdout.readline()
        assert f"at {unit}" in first_line
    finally:
        process.kill()
        process.wait()


def test_runs_started_at_once_with_one_name_never_share_a_folder(tmp_path):
    """Four processes open the same run folder at the same moment: exactly one gets it, and the
    others stop in one line (the folder is created atomically, not checked and then created)."""
    start = time.time() + 2.0  # every process waits for this moment, then opens the run
    program = (
        "import sys, time; from types import SimpleNamespace\n"
        f"sys.path.insert(0, {str(REPO)!r})\n"
        "import experiment\n"
        "args = SimpleNamespace(track=False, checkpoint_frequency=0, resume=None)\n"
        f"time.sleep(max(0.0, {start} - time.time()))\n"
        "experiment.open_run(args, 'race', False, None, 'cpu')\n"
    )
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", program], cwd=tmp_path, stderr=subprocess.PIPE, text=True
        )
        for _ in range(4)
    ]
    results = [(run.wait(timeout=120), run.stderr.read()) for run in runs]
    assert sorted(code for code, _ in results) == [0, 2, 2, 2], results
    refused = [err for code, err in results if code == 2]
    assert all("runs/race exists already" in err and err.count("\n") == 1 for err in refused)


def test_a_run_records_the_cpu_and_the_kernels_torch_picked(tmp_path):
    """Speed, and the last bits of float32 results, depend on the machine: the hyperparameters table names it."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    program = (
        f"import sys; sys.path.insert(0, {str(REPO)!r})\n"
        "from types import SimpleNamespace; import experiment\n"
        "args = SimpleNamespace(track=False, checkpoint_frequency=0, resume=None)\n"
        "experiment.open_run(args, 'machine', False, None, 'cpu').close()\n"
    )
    subprocess.run([sys.executable, "-c", program], cwd=tmp_path, check=True, capture_output=True)
    accumulator = EventAccumulator(str(tmp_path / "runs" / "machine"))
    accumulator.Reload()
    (event,) = accumulator.Tensors("hyperparameters/text_summary")
    table = event.tensor_proto.string_val[0].decode()
    capability = torch.backends.cpu.get_cpu_capability()
    assert f"|machine/cpu|{experiment.cpu_description()}|" in table
    assert f"|machine/torch_cpu_capability|{capability}|" in table and capability in (
        "AVX2",
        "AVX512",
        "DEFAULT",
    )
