"""Where one update call's time goes: torch.profiler over explore_baseline.py's `rlpd_update` at the paper's sizes
(AntMaze's 29-dim state and 8-dim action, 10 LayerNorm critics of 3x256, batch 256), eager or compiled. With
`--compile yes` each Inductor kernel is listed under its own name, so the fused LayerNorm/ReLU kernels show beside the
matrix products that they surround.

    python benchmark/update_profile.py --compile yes --utd 20
"""

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch._inductor.config as inductor_config
import tyro
from torch.profiler import profile

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
import explore_baseline  # noqa: E402
from experiment import check_writable, cpu_description  # noqa: E402


@dataclass
class Args:
    compile: Literal["yes", "no"] = "yes"
    """profile the compiled losses (yes) or the eager ones (no)"""
    utd: int = 20
    """critic minibatch steps per update call"""
    threads: int = 1
    """torch threads"""
    calls: int = 3
    """profiled update calls (after 3 warm-up calls)"""
    rows: int = 25
    """operators and kernels listed, by self time"""
    out: str = "docs/benchmarks/update_profile"
    """markdown output path without the _<compile>_utd<U>.md suffix"""


def make_update(utd, compile_mode):
    """One call of `rlpd_update` at the paper's sizes on a buffer of random transitions, as a function of nothing."""
    settings = explore_baseline.Args(batch_size=256, utd_ratio=utd, num_qs=10, num_min_qs=1)
    settings.target_entropy = -4.0
    torch.manual_seed(0)
    agent = explore_baseline.RLPDAgent(29, 8, 256, 10, 0.05)
    optimizers = agent.make_optimizers(settings)
    loss_fns = explore_baseline.compile_loss_fns(compile_mode, 0)
    rows, rng = 256 * utd, np.random.default_rng(0)
    buffer = explore_baseline.ReplayBuffer(29, 8, 4 * rows, "cpu")
    buffer.extend(
        observations=rng.standard_normal((4 * rows, 29), np.float32),
        actions=rng.uniform(-1, 1, (4 * rows, 8)).astype(np.float32),
        rewards=-np.ones(4 * rows, np.float32),
        masks=np.ones(4 * rows, np.float32),
        next_observations=rng.standard_normal((4 * rows, 29), np.float32),
    )

    def update():
        explore_baseline.rlpd_update(agent, optimizers, buffer.sample(rows), settings, loss_fns)

    return update


def main(args):
    check_writable(args.out)
    torch.set_num_threads(args.threads)
    if args.compile == "yes":
        inductor_config.cpp.enable_kernel_profile = True  # one profiler row per generated kernel
    update = make_update(args.utd, args.compile)
    for _ in range(3):  # the first call compiles
        update()
    with profile() as profiler:
        start = time.perf_counter()
        for _ in range(args.calls):
            update()
        seconds = (time.perf_counter() - start) / args.calls
    events = sorted(
        profiler.key_averages(), key=lambda event: event.self_cpu_time_total, reverse=True
    )
    total = sum(event.self_cpu_time_total for event in events)
    lines = [
        f"# One update call, profiled ({'compiled' if args.compile == 'yes' else 'eager'}, UTD {args.utd})",
        "",
        f"`python benchmark/update_profile.py --compile {args.compile} --utd {args.utd} --threads {args.threads}`",
        "",
        f"{cpu_description()}; torch {torch.__version__}, {args.threads} thread(s); {args.calls} calls after 3 warm-up calls, "
        f"{seconds * 1e3:.0f} ms per call under the profiler. Self time: the time in an operator or kernel itself, "
        "not in what it calls; kernels named `graph_*_cpp_fused_*` are Inductor's generated C++ (the fused "
        "elementwise and reduction work), `aten::bmm` the ensemble's matrix products, `aten::_fused_adam_` Adam.",
        "",
        "| operator or kernel | calls per update | self ms per update | share of self time |",
        "|-|-|-|-|",
    ]
    for event in events[: args.rows]:
        name = event.key if len(event.key) <= 90 else event.key[:87] + "..."
        lines.append(
            f"| `{name}` | {event.count / args.calls:.0f} | {event.self_cpu_time_total / 1e3 / args.calls:.2f} | "
            f"{100 * event.self_cpu_time_total / total:.1f}% |"
        )
    out = REPO / f"{args.out}_{'compiled' if args.compile == 'yes' else 'eager'}_utd{args.utd}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(tyro.cli(Args))
