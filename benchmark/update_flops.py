"""How close one update call is to its float32 floor on this CPU: the floating-point work of explore_baseline.py's
`rlpd_update` at the paper's sizes (AntMaze's 29-dim state and 8-dim action, 10 LayerNorm critics of 3x256, batch 256),
counted by torch's FlopCounterMode, against the rate torch.bmm reaches at the critics' own product, and the update's
measured time, eager and compiled. The products alone, at that rate, are the time no float32 update can beat with
these kernels; what the update takes beyond them is the elementwise work, Adam and the Polyak step.

    OMP_NUM_THREADS=1 python benchmark/update_flops.py --out docs/benchmarks/update_flops.md
"""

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

from experiment import cpu_description  # noqa: E402


@dataclass
class Args:
    utd: List[int] = field(default_factory=lambda: [2, 20])
    """critic minibatch steps per update call, one table row each"""
    rounds: int = 5
    """timed rounds per measurement, after one warm-up; the median is reported"""
    threads: int = 1
    """torch threads"""
    out: str = "docs/benchmarks/update_flops.md"
    """markdown output, relative to the repository"""


def median_seconds(function, rounds):
    function()  # warm-up (and, compiled, the compilation)
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bmm_rate(rounds):
    """GFLOP/s of torch.bmm at the critics' hidden-layer product: 10 members of [256, 256] @ [256, 256]."""
    x, w = torch.randn(10, 256, 256), torch.randn(10, 256, 256)
    calls = 50
    seconds = median_seconds(lambda: [torch.bmm(x, w) for _ in range(calls)], rounds) / calls
    return 2 * 10 * 256**3 / seconds / 1e9


def main(args):
    if args.rounds < 1 or args.threads < 1 or not args.utd or min(args.utd) < 1:
        print("error: --rounds, --threads and every --utd must be at least 1", file=sys.stderr)
        sys.exit(2)
    torch.set_num_threads(args.threads)
    rate = bmm_rate(args.rounds)
    rows = []
    for utd in args.utd:
        update = make_update(utd, "no")
        update()
        with FlopCounterMode(display=False) as counter:
            update()
        flops = counter.get_total_flops()
        eager = median_seconds(update, args.rounds)
        compiled = median_seconds(make_update(utd, "yes"), args.rounds)
        floor = flops / rate / 1e9
        rows.append(
            f"| {utd} | {flops / 1e9:.2f} | {floor * 1e3:.0f} | {eager * 1e3:.0f} ({eager / floor:.2f}x) | "
            f"{compiled * 1e3:.0f} ({compiled / floor:.2f}x) |"
        )
    command = "OMP_NUM_THREADS=1 python benchmark/update_flops.py"
    if args.utd != [2, 20] or args.rounds != 5 or args.threads != 1:
        command += (
            f" --utd {' '.join(map(str, args.utd))} --rounds {args.rounds} --threads {args.threads}"
        )
    lines = [
        "# One update call against its float32 floor",
        "",
        f"`{command} --out {args.out}`",
        "",
        f"- CPU: {cpu_description()}; torch {torch.__version__}, {args.threads} thread(s)",
        f"- torch.bmm at the critics' product (10 x [256, 256] @ [256, 256], float32): {rate:.1f} GFLOP/s, the median"
        f" of {args.rounds} rounds of 50 calls",
        "- FLOP: torch's FlopCounterMode over one eager update call (products only; it counts no elementwise work)",
        "- floor: those FLOP at the torch.bmm rate above, the time the products alone take; eager and compiled: the"
        f" update call's wall time, the median of {args.rounds} calls after one warm-up (and the compilation)",
        "",
        "| UTD | GFLOP per update | floor ms | eager ms (x floor) | compiled ms (x floor) |",
        "|-|-|-|-|-|",
        *rows,
    ]
    out = REPO / args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(tyro.cli(Args))
