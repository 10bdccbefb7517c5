"""How close one update call is to its float32 floor on this CPU: the floating-point work of explore_baseline.py's
`rlpd_update` at the paper's sizes (AntMaze's 29-dim state and 8-dim action, 10 LayerNorm critics of 3x256, batch 256),
counted by torch's FlopCounterMode, against the rate torch.bmm reaches at the critics' own product, and the update's
measured time, eager and compiled. The products alone, at that rate, are the time no float32 update can beat with
these kernels; what the update takes beyond them is the elementwise work, Adam and the Polyak step.

    OMP_NUM_THREADS=1 python benchmark/update_flops.py --out docs/benchmarks/update_flops.md
"""

import os
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import torch
import tyro
from torch.utils.flop_counter import FlopCounterMode

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmark"))
from update_profile import make_update  # noqa: E402

from experiment import check_writable, cpu_description  # noqa: E402


@dataclass
class Args:
    utd: List[int] = field(default_factory=lambda: [2, 20])
    """critic minibatch steps per update call, one table row each"""
    rounds: int = 7
    """interleaved timed rounds per UTD (torch.bmm, eager update, compiled update), after 3 warm-up rounds"""
    threads: int = 1
    """torch threads"""
    out: str = "docs/benchmarks/update_flops.md"
    """markdown output, relative to the repository"""


def seconds(function):
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def critic_products(calls=50):
    """`calls` torch.bmm calls at the critics' hidden-layer product (10 members of [256, 256] @ [256, 256]), and their
    FLOP."""
    x, w = torch.randn(10, 256, 256), torch.randn(10, 256, 256)
    return lambda: [torch.bmm(x, w) for _ in range(calls)], 2 * 10 * 256**3 * calls


def spread(values):
    return f"{statistics.median(values):.2f} [{min(values):.2f}-{max(values):.2f}]"


def main(args):
    check_writable(args.out)
    if args.rounds < 1 or args.threads < 1 or not args.utd or min(args.utd) < 1:
        print("error: --rounds, --threads and every --utd must be at least 1", file=sys.stderr)
        sys.exit(2)
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    products, product_flops = critic_products()
    rows, rates = [], []
    for utd in args.utd:
        eager, compiled = make_update(utd, "no"), make_update(utd, "yes")
        for _ in range(3):  # warm-up (and the compilation), as benchmark/update_profile.py
            products(), eager(), compiled()
        with FlopCounterMode(display=False) as counter:
            eager()
        flops = counter.get_total_flops()
        batched = sum(
            n for op, n in counter.get_flop_counts()["Global"].items() if "bmm" in str(op)
        )
        # interleaved rounds: each round prices the FLOP at its own torch.bmm rate, so a drift in the machine's load
        # moves the floor and the update together
        floors, eager_ratios, compiled_ratios = [], [], []
        for _ in range(args.rounds):
            rate = product_flops / seconds(products)
            floors.append(flops / rate)
            eager_ratios.append(seconds(eager) / floors[-1])
            compiled_ratios.append(seconds(compiled) / floors[-1])
            rates.append(rate / 1e9)
        rows.append(
            f"| {utd} | {flops / 1e9:.2f} | {100 * batched / flops:.1f} % | {statistics.median(floors) * 1e3:.0f} |"
            f" {spread(eager_ratios)} | {spread(compiled_ratios)} |"
        )
    load_after = os.getloadavg()
    command = "OMP_NUM_THREADS=1 python benchmark/update_flops.py"
    if args.utd != [2, 20] or args.rounds != 7 or args.threads != 1:
        command += (
            f" --utd {' '.join(map(str, args.utd))} --rounds {args.rounds} --threads {args.threads}"
        )
    lines = [
        "# One update call against its float32 floor",
        "",
        f"`{command} --out {args.out}`",
        "",
        f"- CPU: {cpu_description()}; torch {torch.__version__}, {args.threads} thread(s)",
        f"- load average (1, 5, 15 min) before: {' '.join(f'{x:.2f}' for x in load_before)}; after:"
        f" {' '.join(f'{x:.2f}' for x in load_after)}",
        f"- torch.bmm at the critics' product (10 x [256, 256] @ [256, 256], float32, 50 calls on the same operands):"
        f" {spread(rates)} GFLOP/s over all rounds",
        "- FLOP: torch's FlopCounterMode over one eager update call (matrix products only; it counts no elementwise"
        " work); batched: the share in torch.bmm, the critic ensemble's products (the rest: the actor's layers)",
        "- floor: those FLOP at the round's torch.bmm rate, the least time the products alone take with these kernels"
        " (the update's operands change from product to product, the rate's stay in cache); eager and compiled: the"
        f" update call's wall time over the round's floor, median [min-max] over {args.rounds} interleaved rounds"
        " after 3 warm-up calls (and the compilation)",
        "",
        "| UTD | GFLOP per update | batched | floor ms (median) | eager / floor | compiled / floor |",
        "|-|-|-|-|-|-|",
        *rows,
    ]
    out = REPO / args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(tyro.cli(Args))
