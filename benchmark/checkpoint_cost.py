"""What the default checkpoint interval costs: the time to write one online checkpoint, against the
time of the update calls between two checkpoints, on the D4RL ant's sizes.

    OMP_NUM_THREADS=1 python benchmark/checkpoint_cost.py --out docs/benchmarks/checkpoint_cost.md

A checkpoint holds the networks, their optimizers and the online buffer, so its cost grows with the
buffer: it is timed at several fills, up to a whole 1M-step run. The script's own classes
(RLPDAgent, RND, RewardModel, ReplayBuffer, and supe.py's SkillVAE) are built as its main block
builds them, and the state is the one its `checkpoint_state` writes. The update calls run as
`--compile auto` runs them in a run of that length (compiled). The time between checkpoints counts
only those calls; the labels, the env and the rest of each step add to it, so the share is, if
anything, smaller in a run. Measured on a CPU only: on a GPU the updates are much faster and the
share larger.
"""

import os
import sys
import tempfile
import time
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task and run modules the scripts import
import experiment  # noqa: E402
import tasks  # noqa: E402

OBS_DIM, ACTION_DIM = 29, 8  # the D4RL ant


# the paper's networks, and the small ones of the CPU sweeps (benchmark/antmaze_cpu.sh)
CONFIGS = {"paper": {}, "sweep": dict(hidden_dim=64, utd_ratio=2, vae_hidden_dim=128)}


@dataclass
class Args:
    config: Literal["paper", "sweep"] = "paper"
    """paper: 10 critics of 3x256 at UTD 20; sweep: width 64 at UTD 2"""
    buffer_rows: tuple[int, ...] = (10_000, 100_000, 1_000_000)
    """online-buffer fills to time a checkpoint at (ExPLORe's buffer reaches 1M in a paper run)"""
    updates: int = 5
    """update calls timed per script"""
    out: str = ""
    """write the markdown table here too (for example docs/benchmarks/checkpoint_cost.md)"""


def script_definitions(name):
    """The script's definitions (everything above its main block), as a module."""
    source = (REPO / name).read_text()
    module = types.ModuleType(Path(name).stem)
    module.__file__ = str(REPO / name)
    sys.modules[module.__name__] = module  # dataclasses look their class's module up
    exec(
        compile(source[: source.index('\nif __name__ == "__main__":')], name, "exec"), vars(module)
    )
    return module


def online_state(script, args, action_dim, rows, loss_fns):
    """What the script's checkpoint_state writes in the online phase, with `rows` in the buffer, and
    one update call."""
    agent = script.RLPDAgent(
        OBS_DIM, action_dim, args.hidden_dim, args.num_qs, args.init_temperature
    )
    rnd = script.RND(OBS_DIM, action_dim, args.hidden_dim, args.rnd_coef)
    reward_model = script.RewardModel(OBS_DIM, action_dim, args.hidden_dim)
    optimizers = {
        **agent.make_optimizers(args),
        "rnd": torch.optim.Adam(rnd.predictor.parameters(), lr=3e-4, fused=True),
        "reward_model": torch.optim.Adam(reward_model.parameters(), lr=3e-4, fused=True),
    }
    buffer = script.ReplayBuffer(OBS_DIM, action_dim, rows, torch.device("cpu"))
    for key, tensor in buffer.storage.items():
        tensor.normal_()
    buffer.size = rows
    # one update, so that every optimizer holds its moments as in a run
    online = buffer.sample(args.utd_ratio * args.batch_size)
    batch = script.interleave(None, online, args.utd_ratio)
    script.rlpd_update(agent, optimizers, batch, args, loss_fns)
    script.update_reward_model(reward_model, optimizers["reward_model"], online, args.utd_ratio)
    rnd.error(online.observations, online.actions).mean().backward()
    optimizers["rnd"].step()

    modules = dict(agent=agent, rnd=rnd, reward_model=reward_model)
    if hasattr(script, "SkillVAE"):  # supe.py's online checkpoint holds its skills too
        horizon = args.skill_horizon
        vae = script.SkillVAE(OBS_DIM, ACTION_DIM, args.vae_hidden_dim, args.skill_dim, horizon)
        modules["vae"] = vae

    def state():
        return {
            "script": script.__name__ + ".py",
            "args": vars(args),
            "run_name": "checkpoint_cost",
            "phase": "online",
            "global_step": rows,
            "episode_index": 0,
            **{name: module.state_dict() for name, module in modules.items()},
            "optimizers": {name: opt.state_dict() for name, opt in optimizers.items()},
            "online_buffer": buffer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "numpy_rng": experiment.numpy_rng_state(),
            "first_goal_step": None,
            "last_eval_success": 0.0,
            "visited_cells": [],
            "ant": "d4rl",
        }

    def update():
        script.rlpd_update(agent, optimizers, batch, args, loss_fns)

    return state, update


if __name__ == "__main__":
    options = tyro.cli(Args)
    if not options.buffer_rows or min(options.buffer_rows) < 1 or options.updates < 1:
        raise SystemExit("error: --buffer-rows and --updates must be positive")
    if options.out:
        experiment.check_writable(options.out)
    torch.manual_seed(0)
    cpu = experiment.cpu_description()
    threads = torch.get_num_threads()
    lines = [
        f"# The cost of the default checkpoint interval (10,000 env steps), {options.config} configuration",
        "",
        f"`OMP_NUM_THREADS={threads} python benchmark/checkpoint_cost.py {' '.join(sys.argv[1:])}` on"
        f" {cpu}, {threads} thread(s), writing to a temporary folder on the local disk. The update"
        f" time is the mean of {options.updates} calls, compiled (the first call, which compiles,"
        " not counted).",
        "",
        "| script | buffer rows | checkpoint | write time | updates per 10k env steps | their time |"
        " checkpoint share |",
        "|-|-|-|-|-|-|-|",
    ]
    for name in ("explore_baseline.py", "supe.py"):
        script = script_definitions(name)
        # the paper's AntMaze run: its domain's settings, the scripts' target entropy
        fields = script.Args.__dataclass_fields__
        config = {key: value for key, value in CONFIGS[options.config].items() if key in fields}
        args = script.Args(env_id="antmaze-medium-diverse-v2", **config)
        tasks.resolve_task(args)
        # ExPLORe updates once per env step over actions; SUPE's high level makes
        # --updates-per-step calls per skill of --skill-horizon env steps, over its skills
        if name == "supe.py":
            action_dim, env_steps_per_row = args.skill_dim, args.skill_horizon
            updates_between = 10_000 // args.skill_horizon * args.updates_per_step
        else:
            action_dim, env_steps_per_row, updates_between = ACTION_DIM, 1, 10_000
        args.target_entropy = -action_dim / 2
        # as --compile auto compiles a run of this length
        loss_fns = script.compile_loss_fns("auto", args.total_timesteps)
        update_time = None
        for env_steps in sorted(options.buffer_rows):
            # SUPE's buffer holds a row per skill
            rows = max(env_steps // env_steps_per_row, 1)
            state, update = online_state(script, args, action_dim, rows, loss_fns)
            if update_time is None:  # the same networks at every fill: timed once
                update()
                start = time.perf_counter()
                for _ in range(options.updates):
                    update()
                update_time = (time.perf_counter() - start) / options.updates
            with tempfile.TemporaryDirectory() as folder:
                path = os.path.join(folder, "checkpoint.pt")
                start = time.perf_counter()
                experiment.save_checkpoint(path, state())
                write_time = time.perf_counter() - start
                size = os.path.getsize(path) / 2**20
            between = updates_between * update_time
            lines.append(
                f"| {name} | {rows:,} | {size:,.0f} MiB | {write_time:.2f} s | {updates_between:,}"
                f" | {between:,.0f} s | {write_time / (write_time + between):.3%} |"
            )
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if options.out:
        Path(options.out).write_text(text)
    print(text)
