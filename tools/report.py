"""Report of a sweep made by tools/benchmark.py: curves, the steps-to-first-goal table and rliable's aggregate metrics.

    python tools/report.py --sweep runs/sweep --out docs/results/pointmaze_cpu
    python tools/report.py --summary docs/results/pointmaze_cpu/summary.csv --out docs/results/pointmaze_cpu
    python tools/report.py --sweep runs/sweep --earlier docs/results/sweep_seeds1-3 --out docs/results/sweep

From the TensorBoard runs of a sweep (--sweep) it writes, under --out:
- <task>.png: eval success rate vs env steps per method, mean over seeds with a 95% bootstrap CI band;
- first_goal.md: env steps to the first training episode that reaches the goal (the paper's Table 1), mean [95% CI]
  per method and task; runs that never reach it count as the run length (censored, marked with >); the best mean and
  every method a Welch t-test (p = 0.05) cannot tell from it are bold; below it, the runs whose first goal came in the
  warm-up (before --warm-up, the runs' --learning-starts: no method has learned yet) and every pair's Welch p-value;
- on mazes, where the scripts log charts/coverage (the fraction of the maze's free cells the training episodes have
  visited, at each evaluation): <task>_coverage.png (its curves, drawn as the success curves) and coverage.md (the
  coverage at the end of the run, mean [95% CI]);
- runs.csv (every evaluation of every run, with the coverage where logged) and summary.csv (one row per run);
- the aggregate metrics of rliable (Agarwal et al., 2021), each with 95% stratified bootstrap CIs (a method's seeds
  resampled within each task):
  - aggregate.md: interquartile mean (IQM) over tasks x seeds of the final success rate and of the mean success over
    the run (sample efficiency);
  - performance_profile.png: the fraction of runs whose final success rate exceeds each threshold tau;
  - probability_of_improvement.md: for each pair of methods, the probability that a run of one ends with a higher
    success rate than a run of the other on the same task (ties count half), averaged over the tasks both have.

With --summary, only the three aggregate outputs are rebuilt, from a summary.csv alone (the runs are not committed):
the curves, first_goal.md, coverage.md and runs.csv need the runs. A summary.csv gives the same aggregates as the sweep
it came from. The aggregate markdown files start with the command that wrote them. No number is edited by hand.
A report into a folder that holds an earlier report removes what that one wrote and this one does not rewrite (the
curves of tasks no longer in the sweep, coverage outputs), so no file there describes another sweep.

--earlier adds the runs of earlier reports, read from their runs.csv and summary.csv, to the sweep's: a sweep that goes
on with more seeds after its first runs' folders are gone is reported whole. The status line names such runs' code as
"as in <folder>/first_goal.md", whose status line names their commits. A run (method, task, seed) in two places is
refused.

rliable scores a method as a runs x tasks matrix, so each of its tasks needs as many seeds: a method whose tasks have
uneven seed counts is scored on each task's lowest-numbered seeds, as many as its scored task with the fewest, and the
aggregate files name it. Methods may have different seed counts. A method missing a task is aggregated over the tasks
it has (the first line of each file says so); a probability of improvement is over the tasks both methods have.
"""

import csv
import glob
import itertools
import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro
from rliable import library as rly
from rliable import metrics
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the run module
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)

SUMMARY_COLUMNS = [
    "method",
    "task",
    "seed",
    "final_success",
    "mean_success",
    "first_goal_env_step",
    "env_steps",
]


@dataclass
class Args:
    sweep: str = "runs/sweep"
    """the sweep folder of tools/benchmark.py (<method>/<task>/seed<k>/runs/<run>/)"""
    summary: str | None = None
    """a summary.csv of this report: rebuild aggregate.md, performance_profile.png and probability_of_improvement.md
    from it alone, without the runs (--sweep is then not read)"""
    out: str = "runs/report"
    """the output folder"""
    bootstrap: int = 2000
    """bootstrap resamples of every confidence interval"""
    seed: int = 0
    """seed of every bootstrap: the curves', first-goal and coverage CIs and rliable's"""
    include_unfinished: bool = False
    """also report runs that have not finished (no `done` marker from tools/benchmark.py), with their curves so far"""
    earlier: tuple[str, ...] = ()
    """folders of earlier reports (their runs.csv and summary.csv) whose runs join the sweep's: more seeds for a sweep
    whose first runs' folders are gone"""
    warm_up: int = 5000
    """the runs' --learning-starts (the scripts' default): first_goal.md names each first goal reached before it, by
    the warm-up policy (random actions, or skills from the VAE's prior) before any learning"""


def read_scalars(run_dir):
    import logging

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    # a resumed run's writer marks the step after its checkpoint, so what was logged from there before the interruption
    # (and then replayed) is dropped: wanted, and tensorboard's warning about it would only mislead
    tensorboard_logger = logging.getLogger("tensorboard")
    if not tensorboard_logger.filters:
        tensorboard_logger.addFilter(
            lambda record: "likely caused by a TensorFlow restart" not in record.getMessage()
        )
    accumulator = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    accumulator.Reload()
    return {
        tag: [(event.step, event.value) for event in accumulator.Scalars(tag)]
        for tag in accumulator.Tags()["scalars"]
    }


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
        # the runner's label ("Online w/ HILP Skills")
        label_file = os.path.join(sweep, method, "method.txt")
        method = Path(label_file).read_text().strip() if os.path.exists(label_file) else method
        scalars = read_scalars(run_dirs[-1])
        # the runner's record of the commits that ran it
        code_file = os.path.join(seed_dir, "code.txt")
        if "eval/success_rate" not in scalars:
            continue
        steps, success = map(np.array, zip(*scalars["eval/success_rate"]))
        first_goal = scalars.get("charts/first_goal_env_step")
        # logged beside each evaluation on mazes
        coverage = dict(scalars.get("charts/coverage", []))
        # NaN: not logged (yet) at that eval
        coverage = np.array([coverage.get(step, np.nan) for step in steps])
        coverage = None if np.isnan(coverage).all() else coverage
        results.setdefault((method, task), []).append({
            "method": method, "task": task, "seed": int(seed_dir.rsplit("seed", 1)[1]), "steps": steps, "success": success,
            "first_goal": first_goal[0][1] if first_goal else None, "length": int(steps[-1]), "coverage": coverage,
            "code": set(Path(code_file).read_text().split("\n")[:-1]) if os.path.exists(code_file) else set(),
        })  # fmt: skip
    return results, unfinished


def load_earlier_report(folder):
    """{(method, task): [run summary, ...]} as load_sweep gives, from the runs.csv and summary.csv of an earlier report."""
    summary = {
        (row["method"], row["task"], row["seed"]): row
        for row in read_summary(f"{folder}/summary.csv")
    }
    if not os.path.isfile(f"{folder}/runs.csv"):
        raise SystemExit(
            f"error: no {folder}/runs.csv: --earlier takes the folder of a report made from a sweep"
        )
    curves = {}
    with open(f"{folder}/runs.csv", newline="") as file:
        reader = csv.DictReader(file)
        needed = ["method", "task", "seed", "env_step", "eval_success_rate"]  # coverage: mazes only
        missing = [column for column in needed if column not in (reader.fieldnames or [])]
        if missing:
            raise SystemExit(
                f"error: {folder}/runs.csv lacks the column(s) {', '.join(missing)}: not a runs.csv of this report"
            )
        try:
            for row in reader:
                key = (row["method"], row["task"], int(row["seed"]))
                coverage = float(row["coverage"]) if row.get("coverage") else np.nan
                curves.setdefault(key, []).append(
                    (int(row["env_step"]), float(row["eval_success_rate"]), coverage)
                )
        except ValueError as error:
            raise SystemExit(f"error: {folder}/runs.csv line {reader.line_num}: {error}")
    if set(curves) != set(summary):
        raise SystemExit(
            f"error: {folder}/runs.csv and summary.csv list different runs: not one report's files"
        )
    results = {}
    for (method, task, seed), points in curves.items():
        steps, success, coverage = map(np.array, zip(*points))
        results.setdefault((method, task), []).append({
            "method": method, "task": task, "seed": seed, "steps": steps, "success": success,
            "first_goal": summary[method, task, seed]["first_goal_env_step"],
            "length": summary[method, task, seed]["env_steps"],
            "coverage": None if np.isnan(coverage).all() else coverage,
            "code": {f"as in {folder}/first_goal.md"},  # the earlier report names the commits that made them
        })  # fmt: skip
    return results


def bootstrap_mean_ci(values, resamples, rng):
    """Mean over axis 0 and its 95% bootstrap CI (rows resampled)."""
    values = np.asarray(values, dtype=float)
    draws = values[rng.integers(0, len(values), size=(resamples, len(values)))].mean(1)
    return values.mean(0), np.percentile(draws, 2.5, axis=0), np.percentile(draws, 97.5, axis=0)


def differs(values, best_values):
    """Welch's t-test at p = 0.05; two samples with no spread (every seed censored at the run length, or one seed each)
    differ only if their means do, where the t-test itself is undefined; a single seed against a spread cannot be
    tested, and counts as different."""
    if np.ptp(values) == 0 and np.ptp(best_values) == 0:
        return not np.isclose(values[0], best_values[0])
    if min(len(values), len(best_values)) < 2:
        return True
    return stats.ttest_ind(values, best_values, equal_var=False).pvalue < 0.05


def align_seeds(runs, key="success"):
    """The seeds' eval curves on one grid: (the seeds' mean env step of each point, [seed, point] of r[key]). A skill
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
        columns.append(dict(zip(grid, zip(r["steps"], r[key]))))
    common = sorted(set.intersection(*(set(column) for column in columns)))
    steps = np.array([[column[k][0] for k in common] for column in columns], dtype=float).reshape(
        len(runs), -1
    )
    return steps.mean(0), np.array([[column[k][1] for k in common] for column in columns]).reshape(
        len(runs), -1
    )


def steps_to_first_goal(run):
    """The env step of the run's first goal, or its length if it never reached one (a lower bound)."""
    return run["first_goal"] if run["first_goal"] is not None else run["length"]


def first_goal_table(results, methods, tasks, resamples, rng):
    lines = ["| task | " + " | ".join(methods) + " |", "|-" * (len(methods) + 1) + "|"]
    for task in tasks:
        samples = {}
        for method in methods:
            runs = results.get((method, task), [])
            samples[method] = [(steps_to_first_goal(r), r["first_goal"] is None) for r in runs]
        means = {m: np.mean([v for v, _ in s]) for m, s in samples.items() if s}
        # a run that never reached the goal counts as its length, a lower bound; the row can be ranked only when every
        # such run is longer than every first goal (always so for finished runs of one length; an unfinished run may
        # not be yet): otherwise nothing is bold
        reached = [v for s in samples.values() for v, censored in s if not censored]
        bounds = [v for s in samples.values() for v, censored in s if censored]
        ranked = not reached or not bounds or min(bounds) >= max(reached)
        best = min(means, key=means.get) if means and ranked else None
        cells = []
        for method in methods:
            if not samples[method]:
                cells.append("-")
                continue
            values = np.array([v for v, _ in samples[method]], dtype=float)
            mean, low, high = bootstrap_mean_ci(values, resamples, rng)
            censored = ">" if any(c for _, c in samples[method]) else ""
            text = f"{censored}{mean:,.0f} [{low:,.0f}, {high:,.0f}]"
            if best is None:
                cells.append(text)
                continue
            best_values = np.array([v for v, _ in samples[best]], dtype=float)
            same_as_best = method == best or not differs(values, best_values)
            cells.append(f"**{text}**" if same_as_best else text)
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return lines


def first_goal_p_values(results, methods, tasks):
    """Per task, Welch's t-test p-value of every pair of methods on the env steps to the first goal (runs that never
    reached it counted as their length, as in the table above)."""
    lines = []
    for task in tasks:
        samples = {}
        for method in methods:
            runs = results.get((method, task), [])
            if len(runs) > 1:
                samples[method] = [steps_to_first_goal(r) for r in runs]
        if len(samples) < 2:
            continue
        lines += [
            "",
            f"{task}:",
            "",
            "| p | " + " | ".join(samples) + " |",
            "|-" * (len(samples) + 1) + "|",
        ]
        for row in samples:
            cells = []
            for column in samples:
                if row == column:
                    cells.append("-")
                    continue
                a, b = np.array(samples[row], dtype=float), np.array(samples[column], dtype=float)
                # no spread on either side: the test is undefined
                undefined = np.ptp(a) == 0 and np.ptp(b) == 0
                cells.append(
                    "-" if undefined else f"{stats.ttest_ind(a, b, equal_var=False).pvalue:.3f}"
                )
            lines.append(f"| {row} | " + " | ".join(cells) + " |")
    return lines


def plot_task(
    task, results, methods, path, resamples, rng, key="success", label="eval success rate"
):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    for index, method in enumerate(methods):
        runs = results.get((method, task))
        if not runs:
            continue
        steps, values = align_seeds(runs, key)
        # a point some seed has not logged (a live run's coverage) is dropped
        logged = ~np.isnan(values).any(0)
        steps, values = steps[logged], values[:, logged]
        if not len(steps):
            continue
        mean, low, high = bootstrap_mean_ci(values, resamples, rng)
        seeds = f"{len(runs)} seed" + ("s" if len(runs) != 1 else "")
        axis.plot(steps, mean, color=f"C{index}", linewidth=2, label=f"{method} ({seeds})")
        axis.fill_between(steps, low, high, color=f"C{index}", alpha=0.2, linewidth=0)
    axis.set_xlabel("env steps")
    axis.set_ylabel(label)
    axis.set_ylim(-0.05, 1.05)
    axis.set_title(task)
    legend = axis.legend(loc="upper left", fontsize=8)
    for text, line in zip(legend.get_texts(), legend.get_lines()):
        text.set_color(line.get_color())
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def coverage_table(results, methods, tasks, resamples, rng):
    """The coverage at each run's last logged evaluation, mean [95% bootstrap CI] over seeds."""
    lines = ["| task | " + " | ".join(methods) + " |", "|-" * (len(methods) + 1) + "|"]
    for task in tasks:
        cells = []
        for method in methods:
            runs = results.get((method, task))
            if not runs:
                cells.append("-")
                continue
            finals = [r["coverage"][~np.isnan(r["coverage"])][-1] for r in runs]
            mean, low, high = bootstrap_mean_ci(finals, resamples, rng)
            cells.append(f"{mean:.2f} [{low:.2f}, {high:.2f}]")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return lines


def summarize(results):
    """One summary.csv row per run: its final and mean eval success, first goal (None: never reached) and length."""
    return [{"method": r["method"], "task": r["task"], "seed": r["seed"], "final_success": float(r["success"][-1]),
             "mean_success": float(r["success"].mean()), "first_goal_env_step": r["first_goal"], "env_steps": r["length"]}
            for runs in results.values() for r in runs]  # fmt: skip


def read_summary(path):
    """The rows of a summary.csv written by this report, numbers parsed."""
    if not os.path.isfile(path):
        raise SystemExit(f"error: no summary file {path}")
    with open(path, newline="") as file:
        reader = csv.DictReader(file)
        missing = [column for column in SUMMARY_COLUMNS if column not in (reader.fieldnames or [])]
        if missing:
            raise SystemExit(
                f"error: {path} lacks the column(s) {', '.join(missing)}: not a summary.csv of this report"
            )
        try:
            rows = [{"method": row["method"], "task": row["task"], "seed": int(row["seed"]),
                     "final_success": float(row["final_success"]), "mean_success": float(row["mean_success"]),
                     "first_goal_env_step": float(row["first_goal_env_step"]) if row["first_goal_env_step"] else None,
                     "env_steps": int(row["env_steps"])} for row in reader]  # fmt: skip
        except ValueError as error:
            raise SystemExit(f"error: {path} line {reader.line_num}: {error}")
    if not rows:
        raise SystemExit(f"error: {path} has no runs")
    return rows


def missing_tasks(rows):
    """The note on the methods that lack some task ('' when every method has every task): an IQM over other tasks is
    not comparable, so the status line says so."""
    tasks = {row["task"] for row in rows}
    by_method = {}
    for row in rows:
        by_method.setdefault(row["method"], set()).add(row["task"])
    lacking = sorted(method for method, its_tasks in by_method.items() if its_tasks != tasks)
    if not lacking:
        return ""
    return f"; not every method has every task ({', '.join(lacking)} lack some): compare their IQMs with care"


def scores_by_task(rows, column):
    """{method: {task: [the column's value per seed, lowest seed first]}}."""
    scores = {}
    for row in sorted(rows, key=lambda row: row["seed"]):
        scores.setdefault(row["method"], {}).setdefault(row["task"], []).append(row[column])
    return dict(sorted(scores.items()))


def score_matrix(by_task, tasks):
    """rliable's [runs, tasks] matrix: each task's lowest-numbered seeds, as many as the task with the fewest has."""
    runs = min(len(by_task[task]) for task in tasks)
    return np.array([by_task[task][:runs] for task in tasks], dtype=float).T


def uneven_seeds(scores):
    """A line per method whose tasks have different seed counts, and so lose seeds in score_matrix."""
    notes = []
    for method, by_task in scores.items():
        counts = {task: len(values) for task, values in sorted(by_task.items())}
        if len(set(counts.values())) > 1:
            listed = ", ".join(f"{task} {count}" for task, count in counts.items())
            kept = min(counts.values())
            kept = f"{kept} lowest-numbered seeds" if kept > 1 else "lowest-numbered seed"
            notes.append(
                f"{method} has uneven seeds per task ({listed}): each task is scored on its {kept}."
            )
    return notes


def iqm(scores):
    """Interquartile mean over all runs and tasks, as the 1-D array rliable's bootstrap expects."""
    return np.array([metrics.aggregate_iqm(scores)])


def interval_estimates(score_dict, func, resamples, seed):
    """rliable's point estimates and 95% stratified bootstrap CIs of func over each entry of score_dict."""
    # rliable's StratifiedBootstrap draws its resamples from numpy's global RNG whatever random_state it is given
    np.random.seed(seed)
    return rly.get_interval_estimates(score_dict, func, reps=resamples)


def with_interval(point, interval):
    """'0.73 [0.20, 1.00]' from rliable's point estimate and CI."""
    low, high = np.ravel(interval)
    return f"{np.ravel(point)[0]:.2f} [{low:.2f}, {high:.2f}]"


def aggregate_table(rows, resamples, seed):
    """Markdown rows: each method's IQM of the final success and of the mean success over the run, with CIs."""
    final = {
        method: score_matrix(s, sorted(s))
        for method, s in scores_by_task(rows, "final_success").items()
    }
    average = {
        method: score_matrix(s, sorted(s))
        for method, s in scores_by_task(rows, "mean_success").items()
    }
    final_iqm, final_ci = interval_estimates(final, iqm, resamples, seed)
    average_iqm, average_ci = interval_estimates(average, iqm, resamples, seed)
    lines = [
        "| method | IQM final success [95% CI] | IQM mean success over the run [95% CI] | runs |",
        "|-|-|-|-|",
    ]
    for method in final:
        lines.append(f"| {method} | {with_interval(final_iqm[method], final_ci[method])} | "
                     f"{with_interval(average_iqm[method], average_ci[method])} | {final[method].size} |")  # fmt: skip
    return lines


def probabilities_of_improvement(scores, resamples, seed):
    """{(x, y): (P(x > y), CI low, CI high)} on the tasks x and y share, for every ordered pair that shares one."""
    pairs = {}
    for x, y in itertools.combinations(scores, 2):
        shared = sorted(set(scores[x]) & set(scores[y]))
        if shared:
            pairs[x, y] = [score_matrix(scores[x], shared), score_matrix(scores[y], shared)]
    points, intervals = interval_estimates(
        pairs, metrics.probability_of_improvement, resamples, seed
    )
    estimates = {}
    for (x, y), point in points.items():
        low, high = np.ravel(intervals[x, y])
        estimates[x, y] = (float(point), float(low), float(high))
        # Mann-Whitney's U counts a tie as half, so P(y > x) = 1 - P(x > y) on every resample
        estimates[y, x] = (1 - float(point), 1 - float(high), 1 - float(low))
    return estimates


def improvement_table(rows, resamples, seed):
    """Markdown rows: P(row > column) on the final success, with CIs; '-' on the diagonal and without shared tasks."""
    scores = scores_by_task(rows, "final_success")
    estimates = probabilities_of_improvement(scores, resamples, seed)
    cells = {pair: f"{p:.2f} [{low:.2f}, {high:.2f}]" for pair, (p, low, high) in estimates.items()}
    lines = ["| P(row > column) | " + " | ".join(scores) + " |", "|-" * (len(scores) + 1) + "|"]
    for x in scores:
        lines.append(f"| {x} | " + " | ".join(cells.get((x, y), "-") for y in scores) + " |")
    return lines


def plot_performance_profile(rows, methods, path, resamples, seed):
    """The fraction of runs whose final success exceeds each threshold, with CIs; colours as in the curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    final = {
        method: score_matrix(s, sorted(s))
        for method, s in scores_by_task(rows, "final_success").items()
    }
    thresholds = np.linspace(0, 1, 51)
    # as in interval_estimates: create_performance_profile takes no random state at all
    np.random.seed(seed)
    profiles, intervals = rly.create_performance_profile(final, thresholds, reps=resamples)
    figure, axis = plt.subplots(figsize=(8, 4))
    plot_utils.plot_performance_profiles(
        profiles, thresholds, performance_profile_cis=intervals, ax=axis,
        colors={method: f"C{methods.index(method)}" for method in final}, xlabel=r"final success rate $\tau$",
        ylabel=r"fraction of runs with final success $> \tau$", labelsize="medium", ticklabelsize="medium",
    )  # fmt: skip
    axis.set_title("performance profile")
    legend = axis.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8, frameon=False)
    for text, line in zip(legend.get_texts(), legend.get_lines()):
        text.set_color(line.get_color())
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write_aggregates(rows, out, header, resamples, seed):
    """aggregate.md, probability_of_improvement.md and performance_profile.png; returns the two tables' lines."""
    methods = sorted({row["method"] for row in rows})
    bootstrap = f"95% stratified bootstrap CIs (rliable, {resamples} resamples, seed {seed})"
    notes = uneven_seeds(scores_by_task(rows, "final_success"))
    aggregate = aggregate_table(rows, resamples, seed)
    improvement = improvement_table(rows, resamples, seed)
    descriptions = {
        "aggregate.md": (f"Interquartile mean over tasks x seeds, {bootstrap}.", aggregate),
        "probability_of_improvement.md": (
            "Probability of improvement on the final success: P(row > column) is the chance that a run of the row's "
            "method ends with a higher success rate than a run of the column's on the same task (ties count half), "
            f"averaged over the tasks both have; {bootstrap}.",
            improvement,
        ),
    }
    for name, (description, table) in descriptions.items():
        paragraphs = [header, description, *(["\n".join(notes)] if notes else []), "\n".join(table)]
        Path(out, name).write_text("\n\n".join(paragraphs) + "\n")
    plot_performance_profile(
        rows, methods, os.path.join(out, "performance_profile.png"), resamples, seed
    )
    return aggregate, improvement


def code_versions(results):
    """The "; code: <commit> (N runs), ..." of the status line, from the runner's code.txt files: which code made the runs."""
    counts = {}
    for runs in results.values():
        for run in runs:
            for version in run["code"]:
                counts[version] = counts.get(version, 0) + 1

    # a commit to its first 10 digits, keeping "with uncommitted changes"; "unknown (...)" as is
    def short(version):
        commit, _, rest = version.partition(" ")
        return (commit[:10] if len(commit) == 40 else commit) + (f" {rest}" if rest else "")

    listed = ", ".join(
        f"{short(version)} ({count} run{'s' * (count != 1)})"
        for version, count in sorted(counts.items())
    )
    return f"; code: {listed}" if listed else ""


def remove_stale_outputs(out, tasks, maze_tasks, coverage_md):
    """Delete what an earlier report wrote into `out` and this one does not rewrite (the curves of a task no longer in
    the sweep, coverage outputs where this sweep's runs logged none), so that no output of another sweep passes for
    this one's. Only names a report makes: coverage.md, and the curves of the tasks in the earlier report's runs.csv."""
    earlier_tasks = set()
    if Path(out, "runs.csv").exists():
        with open(Path(out, "runs.csv"), newline="") as file:
            reader = csv.DictReader(file)
            earlier_tasks = (
                {row["task"] for row in reader} if "task" in (reader.fieldnames or []) else set()
            )
    stale = [Path(out, f"{task}.png") for task in sorted(earlier_tasks - set(tasks))]
    stale += [
        Path(out, f"{task}_coverage.png")
        for task in sorted(earlier_tasks | set(tasks))
        if task not in maze_tasks
    ]
    stale += [] if coverage_md else [Path(out, "coverage.md")]
    for path in stale:
        if path.exists():
            path.unlink()
            print(f"removed {path}: an earlier report's, which this sweep does not rewrite")


def report_sweep(args, rng):
    """The outputs that need the runs: curves, first_goal.md, runs.csv and summary.csv; returns (summary rows, status,
    first-goal table)."""
    results, unfinished = load_sweep(args.sweep, args.include_unfinished)
    # where each run comes from, to name both places of a run that two of them hold
    origin = {(*key, run["seed"]): args.sweep for key, runs in results.items() for run in runs}
    for folder in args.earlier:
        for key, runs in load_earlier_report(folder).items():
            for run in runs:
                run_id = (*key, run["seed"])
                if run_id in origin:
                    where = f"in {origin[run_id]} and in {folder}"
                    raise SystemExit(
                        f"error: {key[0]} on {key[1]}, seed {run['seed']}, is {where}: a run joins a report once"
                    )
                origin[run_id] = folder
            results.setdefault(key, []).extend(runs)
    # seed order, wherever a run came from: the bootstraps resample in it
    for runs in results.values():
        runs.sort(key=lambda run: run["seed"])
    if not results:
        raise SystemExit(
            f"error: no finished runs under {args.sweep}/<method>/<task>/seed<k>/ (--include-unfinished: runs in progress)"
        )
    methods = sorted({method for method, _ in results})
    tasks = sorted({task for _, task in results})
    rows = summarize(results)
    os.makedirs(args.out, exist_ok=True)
    for task in tasks:
        plot_task(
            task, results, methods, os.path.join(args.out, f"{task}.png"), args.bootstrap, rng
        )
    table = first_goal_table(results, methods, tasks, args.bootstrap, rng)
    # the coverage where every run of the task logged it; a task where only some did is named in coverage.md
    logs_coverage = {
        t: [r["coverage"] is not None for m in methods for r in results.get((m, t), [])]
        for t in tasks
    }
    maze_tasks = [t for t in tasks if all(logs_coverage[t])]
    partly = [t for t in tasks if any(logs_coverage[t]) and not all(logs_coverage[t])]
    for task in maze_tasks:
        path = os.path.join(args.out, f"{task}_coverage.png")
        plot_task(
            task,
            results,
            methods,
            path,
            args.bootstrap,
            rng,
            "coverage",
            "coverage (fraction of free cells visited)",
        )
    remove_stale_outputs(args.out, tasks, maze_tasks, coverage_md=bool(maze_tasks or partly))
    status = f"{len(rows)} runs" + (
        f"; {len(unfinished)} unfinished left out: {', '.join(unfinished)}" if unfinished else ""
    )
    status += missing_tasks(rows) + code_versions(results)
    with open(os.path.join(args.out, "first_goal.md"), "w") as file:
        file.write(f"Sweep `{args.sweep}`: {status}.\n\n"
                   "Env steps to the first goal-reaching training episode, mean [95% bootstrap CI] over seeds (with "
                   "few seeds the interval is about their range); > marks runs that never reached it (counted as the "
                   "run length); bold: best or not different from "
                   "it (Welch t-test, p = 0.05; no bold in a row where a run that has not reached the goal is shorter "
                   "than another run's first goal, as an unfinished one can be).\n\n" + "\n".join(table) + "\n")  # fmt: skip
        early = [
            f"{r['method']} on {r['task']}, seed {r['seed']}, at {r['first_goal']:,.0f}"
            for runs in results.values()
            for r in runs
            if r["first_goal"] is not None and r["first_goal"] < args.warm_up
        ]
        if early:
            policy = "the warm-up policy (random actions, or skills from the VAE's prior) before any learning"
            before = f"First goals before env step {args.warm_up:,} (--learning-starts), reached by {policy}"
            file.write(f"\n{before}: {'; '.join(early)}.\n")
        p_values = first_goal_p_values(results, methods, tasks)
        if p_values:
            file.write("\nWelch's t-test p-value of each pair of methods with at least two seeds on the same "
                       "numbers (two-sided; '-' where neither side has any spread; a run that has not reached the "
                       "goal counts as its length, so unfinished runs make these p-values provisional):\n")  # fmt: skip
            file.write("\n".join(p_values) + "\n")
    if maze_tasks or partly:
        with open(os.path.join(args.out, "coverage.md"), "w") as file:
            file.write(f"Sweep `{args.sweep}`: {status}.\n\nCoverage at each run's last evaluation (the fraction of the "
                       "maze's free cells its training episodes visited), mean [95% bootstrap CI] over seeds."
                       + (f" Left out, as some of their runs logged no coverage: {', '.join(partly)}." if partly else "")
                       + "\n\n"
                       + ("\n".join(coverage_table(results, methods, maze_tasks, args.bootstrap, rng)) if maze_tasks
                          else "No task has coverage in every run.") + "\n")  # fmt: skip
    with open(os.path.join(args.out, "runs.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["method", "task", "seed", "env_step", "eval_success_rate", "coverage"])
        for runs in results.values():
            for r in runs:
                coverage = (
                    r["coverage"] if r["coverage"] is not None else np.full(len(r["steps"]), np.nan)
                )
                writer.writerows(
                    [
                        r["method"],
                        r["task"],
                        r["seed"],
                        int(s),
                        float(v),
                        "" if np.isnan(c) else float(c),
                    ]
                    for s, v, c in zip(r["steps"], r["success"], coverage)
                )
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(SUMMARY_COLUMNS)
        for row in rows:
            first_goal = row["first_goal_env_step"]
            writer.writerow([*(row[column] for column in SUMMARY_COLUMNS[:5]), "" if first_goal is None else first_goal,
                             row["env_steps"]])  # fmt: skip
    return rows, status, table


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_writable(args.out)
    if args.bootstrap < 1:
        print(
            f"error: --bootstrap {args.bootstrap} must be >= 1 (resamples of every bootstrap)",
            file=sys.stderr,
        )
        sys.exit(2)
    for folder in args.earlier:
        if args.summary or os.path.abspath(folder) == os.path.abspath(args.out):
            clash = (
                "--summary rebuilds from one file"
                if args.summary
                else "it is the --out folder, which is rewritten"
            )
            print(
                f"error: --earlier {folder}: {clash}; keep the earlier report in a folder of its own",
                file=sys.stderr,
            )
            sys.exit(2)
    command = shlex.join(["python", *sys.argv])
    if args.summary:
        rows = read_summary(args.summary)
        status, table = f"{len(rows)} runs" + missing_tasks(rows), []
        os.makedirs(args.out, exist_ok=True)
    else:
        rows, status, table = report_sweep(args, np.random.default_rng(args.seed))
    aggregate, improvement = write_aggregates(
        rows, args.out, f"`{command}`: {status}.", args.bootstrap, args.seed
    )
    print(
        "\n".join([status, ""] + (table + [""] if table else []) + aggregate + [""] + improvement)
    )
    if args.summary:
        print(
            "from the summary alone: the curves, first_goal.md, coverage.md and runs.csv need the runs (--sweep)"
        )
    print(f"wrote {args.out}/")
