"""Report of a sweep made by tools/benchmark.py: curves, the steps-to-first-goal table and an aggregate IQM.

    python tools/report.py --sweep runs/sweep --out docs/results/pointmaze_cpu

Writes, under --out:
- <task>.png: eval success rate vs env steps per method, mean over seeds with a 95% bootstrap CI band;
- first_goal.md: env steps to the first training episode that reaches the goal (the paper's Table 1), mean [95% CI]
  per method and task; runs that never reach it count as the run length (censored, marked with >); the best mean and
  every method a Welch t-test (p = 0.05) cannot tell from it are bold;
- aggregate.md: interquartile mean (IQM) over tasks x seeds of the final success rate and of the mean success over the
  run (sample efficiency), with 95% stratified bootstrap CIs (seeds resampled within each task, as rliable does);
- runs.csv (every evaluation of every run) and summary.csv (one row per run). No number is edited by hand.
"""

import csv
import glob
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro
from scipy import stats


@dataclass
class Args:
    sweep: str = "runs/sweep"
    """the sweep folder of tools/benchmark.py (<method>/<task>/seed<k>/runs/<run>/)"""
    out: str = "docs/results/sweep"
    """the output folder"""
    bootstrap: int = 2000
    """bootstrap resamples"""
    seed: int = 0
    """seed of the bootstrap"""
    include_unfinished: bool = False
    """also report runs that have not finished (no `done` marker from tools/benchmark.py), with their curves so far"""


def read_scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    accumulator.Reload()
    return {tag: [(event.step, event.value) for event in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}


def load_sweep(sweep, include_unfinished=False):
    """{(method, task): [run summary, ...]} with each run's eval curve and first goal; the unfinished runs left out."""
    results, unfinished = {}, []
    for seed_dir in sorted(glob.glob(os.path.join(sweep, "*", "*", "seed*"))):
        run_dirs = sorted(glob.glob(os.path.join(seed_dir, "runs", "*")))
        if not run_dirs:
            continue
        if not include_unfinished and not os.path.exists(os.path.join(seed_dir, "done")):
            unfinished.append(os.path.relpath(seed_dir, sweep))
            continue
        method, task = seed_dir.split(os.sep)[-3:-1]
        label_file = os.path.join(sweep, method, "method.txt")  # the runner's label ("Online w/ HILP Skills")
        method = Path(label_file).read_text().strip() if os.path.exists(label_file) else method
        scalars = read_scalars(run_dirs[-1])
        if "eval/success_rate" not in scalars:
            continue
        steps, success = map(np.array, zip(*scalars["eval/success_rate"]))
        first_goal = scalars.get("charts/first_goal_env_step")
        results.setdefault((method, task), []).append({
            "method": method, "task": task, "seed": int(seed_dir.rsplit("seed", 1)[1]), "steps": steps, "success": success,
            "first_goal": first_goal[0][1] if first_goal else None, "length": int(steps[-1]),
        })  # fmt: skip
    return results, unfinished


def iqm(scores):
    """Interquartile mean: the mean of the middle 50% of the scores."""
    return stats.trim_mean(np.asarray(scores, dtype=float), 0.25)


def stratified_bootstrap_iqm(scores_by_task, resamples, rng):
    """IQM over all tasks and seeds, with a 95% CI from resampling the seeds within each task."""
    point = iqm(np.concatenate(list(scores_by_task.values())))
    draws = [iqm(np.concatenate([rng.choice(s, size=len(s), replace=True) for s in scores_by_task.values()]))
             for _ in range(resamples)]  # fmt: skip
    return point, np.percentile(draws, 2.5), np.percentile(draws, 97.5)


def bootstrap_mean_ci(values, resamples, rng):
    """Mean over axis 0 and its 95% bootstrap CI (rows resampled)."""
    values = np.asarray(values, dtype=float)
    draws = values[rng.integers(0, len(values), size=(resamples, len(values)))].mean(1)
    return values.mean(0), np.percentile(draws, 2.5, axis=0), np.percentile(draws, 97.5, axis=0)


def differs(values, best_values):
    """Welch's t-test at p = 0.05; two samples with no spread (every seed censored at the run length) differ only if
    their means do, where the t-test itself is undefined."""
    if np.ptp(values) == 0 and np.ptp(best_values) == 0:
        return not np.isclose(values[0], best_values[0])
    return stats.ttest_ind(values, best_values, equal_var=False).pvalue < 0.05


def align_seeds(runs):
    """The seeds' eval curves on one grid: (the seeds' mean env step of each point, [seed, point] success). A skill
    method evaluates at the first step past each multiple of the eval frequency (2500, 2502, 5003, ...), so every eval
    is snapped to the nearest quarter of the median spacing (a final eval off the grid keeps its own point); a point
    some seed lacks is dropped, never shifted."""
    spacings = np.concatenate([np.diff(r["steps"]) for r in runs])
    spacing = np.median(spacings[spacings > 0]) if (spacings > 0).any() else 1.0
    columns = []
    for r in runs:
        grid = np.round(r["steps"] / spacing * 4).astype(int)
        if len(np.unique(grid)) != len(grid):
            raise SystemExit(f"error: {r['method']}/{r['task']}/seed{r['seed']} evaluates more often than its other seeds "
                             f"(every ~{spacing:g} steps): report runs made with the same --eval-frequency")  # fmt: skip
        columns.append(dict(zip(grid, zip(r["steps"], r["success"]))))
    common = sorted(set.intersection(*(set(column) for column in columns)))
    steps = np.array([[column[k][0] for k in common] for column in columns], dtype=float).reshape(len(runs), -1)
    return steps.mean(0), np.array([[column[k][1] for k in common] for column in columns]).reshape(len(runs), -1)


def first_goal_table(results, methods, tasks, resamples, rng):
    lines = ["| task | " + " | ".join(methods) + " |", "|-" * (len(methods) + 1) + "|"]
    for task in tasks:
        samples = {}
        for method in methods:
            runs = results.get((method, task), [])
            samples[method] = [(r["first_goal"] if r["first_goal"] is not None else r["length"], r["first_goal"] is None)
                               for r in runs]  # fmt: skip
        means = {m: np.mean([v for v, _ in s]) for m, s in samples.items() if s}
        best = min(means, key=means.get) if means else None
        cells = []
        for method in methods:
            if not samples[method]:
                cells.append("-")
                continue
            values = np.array([v for v, _ in samples[method]], dtype=float)
            mean, low, high = bootstrap_mean_ci(values, resamples, rng)
            censored = ">" if any(c for _, c in samples[method]) else ""
            text = f"{censored}{mean:,.0f} [{low:,.0f}, {high:,.0f}]"
            best_values = np.array([v for v, _ in samples[best]], dtype=float)
            same_as_best = method == best or (len(values) > 1 and len(best_values) > 1 and not differs(values, best_values))
            cells.append(f"**{text}**" if same_as_best else text)
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return lines


def plot_task(task, results, methods, path, resamples, rng):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    for index, method in enumerate(methods):
        runs = results.get((method, task))
        if not runs:
            continue
        steps, success = align_seeds(runs)
        if not len(steps):
            continue
        mean, low, high = bootstrap_mean_ci(success, resamples, rng)
        seeds = f"{len(runs)} seed" + ("s" if len(runs) != 1 else "")
        axis.plot(steps, mean, color=f"C{index}", linewidth=2, label=f"{method} ({seeds})")
        axis.fill_between(steps, low, high, color=f"C{index}", alpha=0.2, linewidth=0)
    axis.set_xlabel("env steps")
    axis.set_ylabel("eval success rate")
    axis.set_ylim(-0.05, 1.05)
    axis.set_title(task)
    legend = axis.legend(loc="upper left", fontsize=8)
    for text, line in zip(legend.get_texts(), legend.get_lines()):
        text.set_color(line.get_color())
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


if __name__ == "__main__":
    args = tyro.cli(Args)
    rng = np.random.default_rng(args.seed)
    results, unfinished = load_sweep(args.sweep, args.include_unfinished)
    if not results:
        raise SystemExit(
            f"error: no finished runs under {args.sweep}/<method>/<task>/seed<k>/ (--include-unfinished: runs in progress)"
        )
    methods = sorted({method for method, _ in results})
    tasks = sorted({task for _, task in results})
    os.makedirs(args.out, exist_ok=True)
    for task in tasks:
        plot_task(task, results, methods, os.path.join(args.out, f"{task}.png"), args.bootstrap, rng)
    table = first_goal_table(results, methods, tasks, args.bootstrap, rng)
    finished = sum(len(runs) for runs in results.values())
    status = f"{finished} runs" + (f"; {len(unfinished)} unfinished left out: {', '.join(unfinished)}" if unfinished else "")
    uneven = [m for m in methods if any((m, t) not in results for t in tasks)]
    if uneven:  # an IQM over other tasks is not comparable: say so beside the table
        status += f"; not every method has every task ({', '.join(uneven)} lack some): compare their IQMs with care"
    with open(os.path.join(args.out, "first_goal.md"), "w") as file:
        file.write(f"Sweep `{args.sweep}`: {status}.\n\n"
                   "Env steps to the first goal-reaching training episode, mean [95% bootstrap CI] over seeds (with "
                   "few seeds the interval is about their range); > marks runs that never reached it (counted as the "
                   "run length); bold: best or not different from "
                   "it (Welch t-test, p = 0.05).\n\n" + "\n".join(table) + "\n")  # fmt: skip
    aggregate = ["| method | IQM final success [95% CI] | IQM mean success over the run [95% CI] | runs |", "|-|-|-|-|"]
    for method in methods:
        final = {t: np.array([r["success"][-1] for r in results[(method, t)]]) for t in tasks if (method, t) in results}
        average = {t: np.array([r["success"].mean() for r in results[(method, t)]]) for t in tasks if (method, t) in results}
        f, fl, fh = stratified_bootstrap_iqm(final, args.bootstrap, rng)
        a, al, ah = stratified_bootstrap_iqm(average, args.bootstrap, rng)
        aggregate.append(f"| {method} | {f:.2f} [{fl:.2f}, {fh:.2f}] | {a:.2f} [{al:.2f}, {ah:.2f}] | "
                         f"{sum(len(v) for v in final.values())} |")  # fmt: skip
    with open(os.path.join(args.out, "aggregate.md"), "w") as file:
        file.write(
            f"Sweep `{args.sweep}`: {status}.\n\nInterquartile mean over tasks x seeds, 95% stratified bootstrap CIs.\n\n"
            + "\n".join(aggregate)
            + "\n"
        )
    with open(os.path.join(args.out, "runs.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["method", "task", "seed", "env_step", "eval_success_rate"])
        for runs in results.values():
            for r in runs:
                writer.writerows(
                    [r["method"], r["task"], r["seed"], int(s), float(v)] for s, v in zip(r["steps"], r["success"])
                )
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["method", "task", "seed", "final_success", "mean_success", "first_goal_env_step", "env_steps"])
        for runs in results.values():
            for r in runs:
                writer.writerow([r["method"], r["task"], r["seed"], float(r["success"][-1]), float(r["success"].mean()),
                                 r["first_goal"] if r["first_goal"] is not None else "", r["length"]])  # fmt: skip
    print("\n".join([status, ""] + table + [""] + aggregate))
    print(f"wrote {args.out}/")
