"""Where one env step's time goes, end to end: a real run of a method script (acting, the env, the buffers, the bonuses,
the reward model, the update), with a wall-clock timer around each piece the main loop calls.

    python benchmark/step_cost.py --script explore_baseline.py --config paper
    python benchmark/step_cost.py --script supe.py --config sweep

The script's definitions are executed first, the pieces below are wrapped with timers, then its main block runs
unchanged. The run uses the locally made AntMaze data on the D4RL ant (tools/make_maze_dataset.py; --dataset-id) and
starts learning early (--learning-starts, the same for RND and the reward model) so that most of its steps learn. A
piece called inside another timed piece (env.step inside run_skill, RND.bonus inside label_offline_batch) is listed
under it and not counted twice; "the rest of the loop" is the loop's wall time minus the timed pieces (Python glue,
logging, the RND update's optimizer step). `--config paper`: the paper's networks (10 critics of 3x256, UTD 20);
`sweep`: the settings of benchmark/antmaze_cpu.sh (width 64, UTD 2).
"""

import sys
import time
import types
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task module the scripts import
from experiment import check_writable, cpu_description  # noqa: E402

CONFIGS = {"paper": [], "sweep": ["--hidden-dim", "64", "--utd-ratio", "2"]}
SKILL_FLAGS = [
    "--offline-steps",
    "50",
    "--vae-hidden-dim",
    "64",
    "--vae-batch-size",
    "64",
]  # skill quality is beside the point
FUNCTIONS = ["rlpd_update", "label_offline_batch", "interleave", "update_reward_model", "run_skill"]
METHODS = {
    "RND": ["bonus", "error"],
    "Actor": ["sample"],
    "ReplayBuffer": ["add", "sample"],
    "SkillVAE": ["act"],
}
SETUP = ["load_dataset", "pretrain_skills", "relabel_segments", "evaluate", "make_env"]


@dataclass
class Args:
    script: Literal["explore_baseline.py", "supe.py", "online_traj_skill.py"] = (
        "explore_baseline.py"
    )
    """the method to time"""
    config: Literal["paper", "sweep"] = "paper"
    """paper: 10 critics of 3x256 at UTD 20; sweep: width 64 at UTD 2 (benchmark/antmaze_cpu.sh)"""
    env_steps: int = 400
    """env steps of the timed run"""
    learning_starts: int = 100
    """env steps of random acting before the updates, RND and reward model start"""
    dataset_id: str = "local/antmaze/medium-diverse-d4rl-ant-v0"
    """offline data (made by tools/make_maze_dataset.py)"""
    compile: Literal["auto", "yes", "no"] = "no"
    """the script's --compile (its first update call, the compilation, is reported apart)"""
    out: str = "docs/benchmarks/step_cost"
    """markdown output path prefix; _<script>_<config>.md is appended"""


class Timers:
    """Wall time and calls per path of pieces: env.step inside run_skill is another row than env.step itself."""

    def __init__(self):
        self.total, self.calls, self.first, self.stack = (
            defaultdict(float),
            defaultdict(int),
            {},
            [],
        )

    def wrap(self, name, function):
        def timed(*args, **kwargs):
            key = (*self.stack, name)  # the path of timed pieces down to this one
            self.stack.append(name)
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                self.first.setdefault(key, elapsed)
                self.total[key] += elapsed
                self.calls[key] += 1
                self.stack.pop()

        return timed


def timed_env(env, timers):
    env.step = timers.wrap("env.step", env.step)
    return env


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_writable(args.out)
    if not 0 <= args.learning_starts < args.env_steps:
        raise SystemExit("error: --learning-starts must be in [0, --env-steps)")
    script = REPO / args.script
    flags = ["--env", "antmaze-medium-diverse-v2", "--dataset-id", args.dataset_id, "--ant", "d4rl"]
    flags += [
        "--total-timesteps",
        str(args.env_steps),
        "--learning-starts",
        str(args.learning_starts),
    ]
    flags += [
        "--rnd-learning-starts",
        str(args.learning_starts),
        "--eval-episodes",
        "1",
        "--eval-frequency",
        "1000000",
    ]
    flags += [
        "--compile",
        args.compile,
        "--exp-name",
        f"step_cost_{args.config}",
        *CONFIGS[args.config],
    ]
    if args.script != "online_traj_skill.py":
        flags += ["--rm-learning-starts", str(args.learning_starts)]
    if args.script != "explore_baseline.py":
        flags += SKILL_FLAGS
    source = script.read_text()
    split = source.index('\nif __name__ == "__main__":')
    module = types.ModuleType("step_cost_target")
    module.__file__ = str(script)
    sys.modules[module.__name__] = module  # dataclasses and tyro look their class's module up
    namespace = module.__dict__
    exec(compile(source[:split], str(script), "exec"), namespace)
    timers = Timers()
    for name in FUNCTIONS + SETUP:
        if name in namespace:
            namespace[name] = timers.wrap(name, namespace[name])
    # the setup the scripts call through the modules
    tasks, experiment = namespace["tasks"], namespace["experiment"]
    tasks.load_dataset = timers.wrap("load_dataset", tasks.load_dataset)
    experiment.evaluate = timers.wrap("evaluate", experiment.evaluate)
    make_env = tasks.make_env
    tasks.make_env = lambda *a, **k: timed_env(make_env(*a, **k), timers)
    for cls, methods in METHODS.items():
        if (
            cls == "Actor" and args.compile != "no"
        ):  # the compiled actor loss calls Actor.sample: a timer would break its graph
            continue
        for method in methods if cls in namespace else ():
            setattr(
                namespace[cls],
                method,
                timers.wrap(f"{cls}.{method}", getattr(namespace[cls], method)),
            )
    # the main block at its own line numbers
    main = "\n" * source[:split].count("\n") + source[split:]
    sys.argv = [str(script), *flags]
    namespace["__name__"] = "__main__"
    # torch.compile resolves globals through it
    own_main, sys.modules["__main__"] = sys.modules["__main__"], module
    start = time.time()
    exec(compile(main, str(script), "exec"), namespace)
    wall = time.time() - start
    sys.modules["__main__"] = own_main

    # the first update call compiles when --compile is on: it goes with the setup, out of the per-step figures
    first_update = timers.first.get(("rlpd_update",), 0.0)
    timers.total[("rlpd_update",)] -= first_update
    timers.calls[("rlpd_update",)] -= 1
    setup = sum(timers.total[(name,)] for name in SETUP) + first_update
    loop = wall - setup
    top = sorted(
        (key for key in timers.total if len(key) == 1 and key[0] not in SETUP),
        key=lambda k: -timers.total[k],
    )
    rest = loop - sum(timers.total[key] for key in top)
    per_step = 1e3 / args.env_steps
    lines = [
        f"# One env step of {args.script}, `{args.config}` config, end to end",
        "",
        f"`python benchmark/step_cost.py --script {args.script} --config {args.config} --env-steps {args.env_steps} "
        f"--learning-starts {args.learning_starts} --compile {args.compile}` (the run: `{args.script} {' '.join(flags)}`)",
        "",
        f"{cpu_description()}; {torch.get_num_threads()} torch thread(s).",
        "",
        f"{args.env_steps} env steps, {args.env_steps - args.learning_starts} of them with learning; the loop took "
        f"{loop:.1f} s, **{loop * per_step:.1f} ms per env step** ({setup:.1f} s of setup and evaluation apart).",
        "",
        "| piece | calls | ms per env step | share of the loop |",
        "|-|-|-|-|",
    ]

    def row(key):
        share = timers.total[key] / loop
        name = "of which " * (len(key) > 1) + "&nbsp;&nbsp;" * (len(key) - 2) + f"`{key[-1]}`"
        lines.append(
            f"| {name} | {timers.calls[key]} | {timers.total[key] * per_step:.2f} | {share:.1%} |"
        )
        children = [c for c in timers.total if len(c) == len(key) + 1 and c[:-1] == key]
        for child in sorted(children, key=lambda c: -timers.total[c]):
            row(child)

    for key in top:
        row(key)
    lines.append(f"| the rest of the loop | | {rest * per_step:.2f} | {rest / loop:.1%} |")
    lines += ["", "| setup and evaluation (not per step) | calls | s |", "|-|-|-|"]
    lines += [
        f"| `{name}` | {timers.calls[(name,)]} | {timers.total[(name,)]:.1f} |"
        for name in SETUP
        if (name,) in timers.calls
    ]
    lines.append(
        f"| the first `rlpd_update` (with --compile: the compilation) | 1 | {first_update:.1f} |"
    )
    out = Path(f"{REPO / args.out}_{script.stem}_{args.config}.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
