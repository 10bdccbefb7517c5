"""Learning curves and a summary table from the TensorBoard logs of several runs, grouped by a label.

    python tools/plot_runs.py --groups "ExPLORe=runs/*explore_sanity*" "Online=runs/*online_sanity*" \
        --out docs/benchmarks/explore_sanity --title "pointmaze-umaze-v2"

Writes <out>.png (eval success rate vs env steps: mean over seeds and every seed faintly), <out>.csv (every logged
eval point of every run) and <out>.md (per-run final and best success, first eval step with success >= threshold,
first goal env step).
"""

import csv
import glob
import os
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the run module
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)


@dataclass
class Args:
    groups: List[str] = field(default_factory=list)
    """label=glob pairs, one per method (each glob matches the run folders of one method, one per seed)"""
    out: str = "runs/plots"
    """output path without extension"""
    tag: str = "eval/success_rate"
    """the scalar to plot"""
    threshold: float = 0.8
    """the success level whose first crossing the table reports"""
    title: str = ""
    """the plot title"""


def read_scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    accumulator.Reload()
    return {
        tag: [(event.step, event.value) for event in accumulator.Scalars(tag)]
        for tag in accumulator.Tags()["scalars"]
    }


def fail(message):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def script_of(run_dir):
    """The script that made a run, from the command.txt every run writes (None for runs made before it did)."""
    command = os.path.join(run_dir, "command.txt")
    if not os.path.exists(command):
        return None
    return os.path.basename(shlex.split(Path(command).read_text().splitlines()[0])[1])


def read_groups(args):
    """{label: {run folder: scalars}}, every group checked before anything is written."""
    if not args.groups:
        fail('--groups needs at least one "label=glob" pair')
    groups = {}
    for group in args.groups:
        label, equals, pattern = group.partition("=")
        if not equals or not label:
            fail(f'--groups {group!r} is not "label=glob"')
        runs = sorted(glob.glob(pattern))
        if not runs:
            fail(f"--groups {label}: no run folder matches {pattern!r}")
        scripts = sorted({script_of(run) for run in runs} - {None})
        if len(scripts) > 1:  # --exp-name can give two methods' runs alike names
            fail(
                f"--groups {label}: {pattern!r} matches runs of {' and '.join(scripts)}; narrow the glob to one method"
            )
        groups[label] = {run: read_scalars(run) for run in runs}
        missing = [run for run, scalars in groups[label].items() if args.tag not in scalars]
        if missing:
            fail(f"--groups {label}: {missing[0]} has logged no {args.tag} (is it a run folder?)")
    return groups


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_writable(args.out)
    groups = read_groups(args)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    figure, axis = plt.subplots(figsize=(6, 4))
    header = f"| method | run | final | best | first eval >= {args.threshold:.1f} | first goal env step |"
    rows, table = [], [header, "|-|-|-|-|-|-|"]
    for index, (label, runs) in enumerate(groups.items()):
        color = f"C{index}"
        curves = []
        for run, scalars in runs.items():
            steps, values = map(np.array, zip(*scalars[args.tag]))
            curves.append((steps, values))
            axis.plot(steps, values, color=color, alpha=0.25, linewidth=1)
            crossing = steps[values >= args.threshold]
            first_goal = scalars.get("charts/first_goal_env_step", [(None, None)])[0][1]
            table.append(
                f"| {label} | {os.path.basename(run)} | {values[-1]:.2f} | {values.max():.2f} | "
                f"{int(crossing[0]) if len(crossing) else 'never'} | {int(first_goal) if first_goal else 'never'} |"
            )
            rows += [
                {"method": label, "run": os.path.basename(run), "step": int(s), args.tag: float(v)}
                for s, v in zip(steps, values)
            ]
        common = min(len(steps) for steps, _ in curves)
        mean = np.mean([values[:common] for _, values in curves], axis=0)
        axis.plot(
            curves[0][0][:common],
            mean,
            color=color,
            linewidth=2,
            label=f"{label} (mean of {len(runs)})",
        )
    axis.set_xlabel("env steps")
    axis.set_ylabel(args.tag)
    axis.set_ylim(-0.05, 1.05)
    axis.set_title(args.title)
    legend = axis.legend(loc="upper left")
    for text, line in zip(legend.get_texts(), legend.get_lines()):
        text.set_color(line.get_color())
    figure.tight_layout()
    figure.savefig(args.out + ".png", dpi=120)
    with open(args.out + ".csv", "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with open(args.out + ".md", "w") as file:
        file.write("\n".join(table) + "\n")
    print("\n".join(table))
    print(f"wrote {args.out}.png, .csv, .md")
