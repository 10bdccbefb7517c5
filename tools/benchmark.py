"""Sweep runner: methods x tasks x seeds (x shared extra flags) -> one run folder each, executed by N local worker
processes, or submitted as a SLURM job array through submitit. Finished runs are skipped and interrupted runs resume
from their checkpoint, so the same command can be repeated until the sweep is complete.

    python tools/benchmark.py --out runs/sweep --workers 2 --tasks pointmaze-medium-v2 --seeds 1 2 3 \
        --methods "SUPE=supe.py" "ExPLORe=explore_baseline.py" \
                  "Online=explore_baseline.py --offline-ratio 0 --no-rnd-offline" \
        --extra="--dataset-id local/pointmaze/medium-planner-v0 --hidden-dim 64"
    python tools/benchmark.py ... --slurm --slurm-partition gpu      # the same runs as a SLURM array

Each run lives in <out>/<method>/<task>/seed<k>/ with its exact command lines (command.txt: the first, then one per
restart), its output (log.txt), the commit of the code that ran it (code.txt, one line per start: a sweep that spans
sessions may span commits; tools/report.py lists them), its TensorBoard folder (runs/<run name>/) and, once it exited
cleanly, a `done` marker; <out>/<method>/method.txt keeps the method's label for the report. Each run starts in its own
folder, so the runner makes the values of --dataset-path, --skill-checkpoint and --resume absolute; any other relative
path in a flag resolves inside the run's folder. It prints a line when a run starts and when it ends; a failed run's
last log lines follow. A run that failed before it logged anything (a bad flag) is started again with the new flags.
"""

import glob
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the run module
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)


@dataclass
class Args:
    methods: List[str] = field(default_factory=lambda: ["SUPE=supe.py"])
    """label=script [flags] per method; {task} and {seed} in the flags are replaced per run"""
    tasks: List[str] = field(default_factory=lambda: ["pointmaze-medium-v2"])
    """--env values"""
    seeds: List[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds of every method and task"""
    extra: str = ""
    """flags added to every run, the shared scaled-down configuration (write --extra="--flag value ...")"""
    out: str = "runs/sweep"
    """the sweep folder"""
    workers: int = 1
    """local runs at a time"""
    threads_per_run: int = 1
    """OMP_NUM_THREADS of each run"""
    checkpoint_frequency: int = 10_000
    """passed to every run, so interrupted runs resume"""
    dry_run: bool = False
    """print the runs and their state, run nothing"""
    slurm: bool = False
    """submit the pending runs as a SLURM job array with submitit instead of running them here"""
    slurm_partition: Optional[str] = None
    """the SLURM partition"""
    slurm_timeout_min: int = 4320
    """time limit of each array task"""
    slurm_cpus_per_task: int = 4
    """CPUs of each array task"""
    slurm_gpus_per_task: int = 1
    """GPUs of each array task"""
    slurm_parallelism: int = 64
    """array tasks running at once"""
    local_executor: bool = False
    """with --slurm: use submitit's LocalExecutor (tests and debugging) instead of SLURM"""


@dataclass
class Run:
    method: str
    task: str
    seed: int
    folder: str
    argv: List[str]

    def state(self):
        if os.path.exists(os.path.join(self.folder, "done")):
            return "done"
        return "resumable" if self.checkpoint() else "pending"

    def changed(self):
        """Whether this folder's run was started with other flags (its first command line; the interpreter, the script's
        folder and the checkpoint frequency, which cannot change results, aside)."""
        command = os.path.join(self.folder, "command.txt")
        lines = Path(command).read_text().splitlines() if os.path.exists(command) else []
        if not lines or self.never_logged():
            return False
        _, script, *flags = shlex.split(lines[0])
        same_script = os.path.basename(script) == os.path.basename(self.argv[0])
        return not same_script or strip_checkpointing(flags) != strip_checkpointing(self.argv[1:])

    def never_logged(self):
        """It was started (so it has a command.txt) but failed before it opened its run folder: a bad flag."""
        return not glob.glob(os.path.join(self.folder, "runs", "*")) and not os.path.exists(
            os.path.join(self.folder, "done")
        )

    def checkpoint(self):
        found = sorted(glob.glob(os.path.join(self.folder, "runs", "*", "checkpoint.pt")))
        return found[-1] if found else None


def strip_checkpointing(flags):
    """The flags without --checkpoint-frequency N (or =N)."""
    kept, flags = [], iter(flags)
    for flag in flags:
        if flag == "--checkpoint-frequency":
            next(flags, None)  # and its value
        elif not flag.startswith("--checkpoint-frequency="):
            kept.append(flag)
    return kept


PATH_FLAGS = ("--dataset-path", "--skill-checkpoint", "--resume")


def absolute_paths(flags):
    """The values of the path flags made absolute (a run starts in its own folder, not where the sweep was started)."""
    flags = list(flags)
    for i, flag in enumerate(flags):
        name, equals, value = flag.partition("=")
        if equals and name in PATH_FLAGS:
            flags[i] = f"{name}={os.path.abspath(value)}"
        elif i > 0 and flags[i - 1] in PATH_FLAGS:
            flags[i] = os.path.abspath(flag)
    return flags


def expand(args):
    """Every method x task x seed, seed-major: an interrupted sweep has every method of its first seeds."""
    runs = []
    for seed in args.seeds:
        for task in args.tasks:
            for method in args.methods:
                label, command = method.split("=", 1)
                script, *flags = shlex.split(command)
                folder = os.path.join(
                    args.out, label.replace(" ", "_").replace("/", "_"), task, f"seed{seed}"
                )
                flags_of_run = absolute_paths(flag.format(task=task, seed=seed) for flag in flags)
                extra = absolute_paths(shlex.split(args.extra))
                argv = [script, "--env", task, "--seed", str(seed), *flags_of_run, *extra]
                argv += ["--checkpoint-frequency", str(args.checkpoint_frequency)]
                runs.append(Run(label, task, seed, folder, argv))
    return runs


def code_version():
    """The commit of the scripts' checkout, marked when a file it tracks was changed since."""
    git = ["git", "-C", str(REPO)]
    try:
        commit = subprocess.run(
            [*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        changes = subprocess.run(
            [*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return commit + (" with uncommitted changes" if changes.stdout.strip() else "")


def execute(run, threads_per_run=1):
    """Run (or resume) one run in its folder; write `done` when it exits cleanly. Returns the exit code."""
    os.makedirs(run.folder, exist_ok=True)
    if run.never_logged():  # an earlier start failed before logging: this start is the run's first
        for name in ("command.txt", "code.txt", "log.txt"):
            if os.path.exists(os.path.join(run.folder, name)):
                os.replace(
                    os.path.join(run.folder, name), os.path.join(run.folder, f"failed_start_{name}")
                )
    argv = [sys.executable, str(REPO / run.argv[0]), *run.argv[1:]]
    checkpoint = run.checkpoint()
    if checkpoint:
        argv += ["--resume", os.path.abspath(checkpoint)]
    # the first line is the original command
    with open(os.path.join(run.folder, "command.txt"), "a") as file:
        file.write(shlex.join(argv) + "\n")
    with open(os.path.join(run.folder, "code.txt"), "a") as file:
        file.write(code_version() + "\n")
    # the label, for the report's legend
    Path(run.folder, "..", "..", "method.txt").write_text(run.method + "\n")
    environment = {**os.environ, "OMP_NUM_THREADS": str(threads_per_run)}
    print(
        f"start {run.method} {run.task} seed {run.seed}" + (" (resuming)" if checkpoint else ""),
        flush=True,
    )
    start = time.time()
    with open(os.path.join(run.folder, "log.txt"), "a") as log:
        code = subprocess.run(
            argv, cwd=run.folder, stdout=log, stderr=subprocess.STDOUT, env=environment
        ).returncode
    took = f"{(time.time() - start) / 60:.1f} min"
    if code == 0:
        Path(run.folder, "done").write_text("")
        print(f"done  {run.method} {run.task} seed {run.seed} in {took}", flush=True)
    else:
        tail = Path(run.folder, "log.txt").read_text(errors="replace").splitlines()[-10:]
        lines = "\n".join(f"    {line}" for line in tail)
        print(
            f"FAILED {run.method} {run.task} seed {run.seed} (exit {code}, {took}): {run.folder}/log.txt ends\n{lines}"
        )
    return code


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_writable(args.out)
    lowest = {"workers": 1, "threads_per_run": 1, "checkpoint_frequency": 0, "slurm_timeout_min": 1,
              "slurm_cpus_per_task": 1, "slurm_gpus_per_task": 0, "slurm_parallelism": 1}  # fmt: skip
    for name, low in lowest.items():
        flag, value = "--" + name.replace("_", "-"), getattr(args, name)
        if value < low:
            print(f"error: {flag} {value} must be >= {low}", file=sys.stderr)
            sys.exit(2)
    for method in args.methods:  # label=script [flags]: checked before anything runs
        label, equals, command = method.partition("=")
        if not equals or not label or not shlex.split(command):
            print(f'error: --methods {method!r} is not "label=script [flags]"', file=sys.stderr)
            sys.exit(2)
        if not (REPO / shlex.split(command)[0]).is_file():
            print(
                f"error: --methods {label}: no script {shlex.split(command)[0]} in {REPO}",
                file=sys.stderr,
            )
            sys.exit(2)
    runs = expand(args)
    changed = [run.folder for run in runs if run.changed()]
    if changed:
        first = f"{changed[0]}/command.txt"
        message = f"{len(changed)} run folders were started with other flags (first: {first})"
        print(f"error: {message}; delete them or pick another --out", file=sys.stderr)
        sys.exit(2)
    todo = [run for run in runs if run.state() != "done"]
    for run in runs:
        print(f"{run.state():9s} {run.folder}  {shlex.join(run.argv)}")
    print(f"{len(runs)} runs, {len(runs) - len(todo)} done, {len(todo)} to run")
    if args.dry_run or not todo:
        sys.exit(0)
    if args.slurm:
        import submitit

        if args.local_executor:
            executor = submitit.LocalExecutor(folder=os.path.join(args.out, "submitit"))
            executor.update_parameters(timeout_min=args.slurm_timeout_min)
        else:
            executor = submitit.AutoExecutor(folder=os.path.join(args.out, "submitit"))
            executor.update_parameters(timeout_min=args.slurm_timeout_min, cpus_per_task=args.slurm_cpus_per_task,
                                       gpus_per_node=args.slurm_gpus_per_task, slurm_partition=args.slurm_partition,
                                       slurm_array_parallelism=args.slurm_parallelism)  # fmt: skip
        jobs = executor.map_array(execute, todo, [args.threads_per_run] * len(todo))
        print(
            f"submitted {len(jobs)} runs: {', '.join(str(job.job_id) for job in jobs[:5])}{' ...' if len(jobs) > 5 else ''}"
        )
        if args.local_executor:
            codes = [job.result() for job in jobs]
            sys.exit(max(codes))
        sys.exit(0)
    with ThreadPoolExecutor(args.workers) as pool:
        codes = list(pool.map(lambda run: execute(run, args.threads_per_run), todo))
    failed = [run.folder for run, code in zip(todo, codes) if code != 0]
    print(
        f"{len(todo) - len(failed)} runs finished"
        + (f", {len(failed)} failed: {', '.join(failed)}" if failed else "")
    )
    sys.exit(1 if failed else 0)
