"""Make OGBench's Cube and Scene datasets here, with the oracles the ogbench wheel ships, in OGBench's own .npz format.

OGBench's manipulation data comes from scripted oracles that run in the env's `data_collection` mode: each episode
starts with a random scene and a random target (a cube pose, a button to toggle, the drawer or the window to move); when
the oracle says it has finished, the env draws a new target and the oracle plans again, until the episode's fixed
length. "play" data uses the plan oracles (a keyframe plan with temporally smoothed noise, `manipspace.oracles.plan`),
"noisy" data the closed-loop markov oracles (`manipspace.oracles.markov`) with Gaussian action noise of a per-episode
scale and 10 % random actions. This tool follows OGBench's `data_gen_scripts/generate_manipspace.py` and the settings
its `commands.sh` gives each dataset: 1001-step episodes, 1000 training episodes (cube-triple 3000), a tenth more for
the validation file, the per-episode cube-stacking probability, its noise levels, and for Scene the redrawing of an
episode whose cube leaves the cameras' view. Each episode is seeded from --seed and its index, so the data is a
function of the flags; finished episodes are kept in `<name>.partial/` beside the output, and running the same command
again after an interruption resumes there. The two files, `<name>.npz` and `<name>-val.npz`, hold observations,
actions, terminals (1 at each episode's last step), qpos, qvel and, for Scene, button_states, as OGBench's downloads
do; they land in OGBench's dataset folder, where `ogbench.make_env_and_datasets(name)` finds them without downloading.
A quality summary is printed at the end: subtasks the oracle finished per 1,000 steps, the fraction of those whose
target the env counted as reached, and the speed.

    OMP_NUM_THREADS=1 python tools/make_ogbench_dataset.py --env cube-double-play-v0
    OMP_NUM_THREADS=1 python tools/make_ogbench_dataset.py --env scene-play-v0
    python -c "import ogbench; env, train, val = ogbench.make_env_and_datasets('cube-double-play-v0')"

What a short run printed on the project's 2-core AMD EPYC, on one thread while other jobs kept the load average at
5-6 (docs/ogbench_data.md has Scene and cube-triple, and how long the full datasets take):

    OMP_NUM_THREADS=1 python tools/make_ogbench_dataset.py --env cube-double-play-v0 --num-episodes 20 \\
        --num-val-episodes 2 --dataset-dir /tmp/ogbench_speed
    quality: 242 subtasks finished (11.0 per 1,000 steps), 97.5% of them reached their target; 95 steps/s (22,022 steps
    in 232 s)

The full datasets (the first two commands: 1,101,100 rows each; cube-triple 3,303,300) take an estimated 1.2 h
(cube-single), 1.4 h (cube-double), 1.7 h (Scene) and 4.7 h (cube-triple) on a core of their own here (the CPU time of
such short runs), and about twice that on the loaded machine.
"""

import dataclasses
import importlib.metadata
import json
import os
import shutil
import signal
import sys
import tempfile
import time
import warnings
import zipfile
from dataclasses import dataclass
from typing import Optional

import numpy as np
import tyro

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from tasks import fail  # noqa: E402  (one line and exit code 2)

OGBENCH_DATASET_DIR = "~/.ogbench/data"  # ogbench.utils.DEFAULT_DATASET_DIR, where its downloader puts and finds files


@dataclass(frozen=True)
class Recipe:
    """One OGBench environment's settings in generate_manipspace.py and commands.sh."""

    env_id: str  # the env the data is collected in, in its data_collection mode
    num_episodes: int  # training episodes (the validation file gets a tenth more)
    p_stack: tuple  # a new cube target lies on another cube with probability U(*p_stack), drawn per episode

    @property
    def scene(self):  # targets of four kinds (cube, button, drawer, window) and the button states
        return self.env_id.startswith("scene")


RECIPES = {
    "cube-single": Recipe("cube-single-v0", 1000, (0.0, 0.0)),
    "cube-double": Recipe("cube-double-v0", 1000, (0.0, 0.25)),
    "cube-triple": Recipe("cube-triple-v0", 3000, (0.05, 0.35)),
    "scene": Recipe("scene-v0", 1000, (0.5, 0.5)),
}
DATASET_TYPES = ("play", "noisy")  # the plan oracles; the markov oracles with action noise
DATASETS = [f"{base}-{kind}-v0" for base in RECIPES for kind in DATASET_TYPES]
# an episode file's counts beside OGBench's rows: they make the quality summary of a resumed run whole
COUNT_KEYS = ("kinds", "finished", "reached", "redrawn")
# commands.sh's --p_random_action for every cube and scene noisy dataset
NOISY_P_RANDOM_ACTION = 0.1


@dataclass
class Args:
    env: str = "cube-double-play-v0"
    """the OGBench dataset to make: {cube-single,cube-double,cube-triple,scene}-{play,noisy}-v0"""
    dataset_dir: str = OGBENCH_DATASET_DIR
    """where <env>.npz and <env>-val.npz go (default: OGBench's dataset folder, where make_env_and_datasets looks)"""
    num_episodes: Optional[int] = None
    """training episodes (default: OGBench's, 1000; cube-triple 3000)"""
    num_val_episodes: Optional[int] = None
    """validation episodes, in <env>-val.npz (default: a tenth of --num-episodes, at least 1)"""
    episode_length: int = 1001
    """rows per episode; OGBench's 1001 give 1000 transitions, since ogbench.load_dataset drops each episode's last row"""
    noise: float = 0.1
    """play: scale of the plan oracle's noise; noisy: the largest per-episode std of the action noise (OGBench's 0.1)"""
    noise_smoothing: float = 0.5
    """play: std, in steps, of the Gaussian filter that makes the plan noise temporally correlated"""
    min_norm: float = 0.4
    """noisy: the markov oracle stretches shorter position differences to this norm before its gain"""
    p_random_action: Optional[float] = None
    """probability of a uniform random action in place of the oracle's (default: play 0, noisy 0.1)"""
    seed: int = 0
    """seed of the episodes: episode i of a seed is the same in every run, also in a resumed one"""
    overwrite: bool = False
    """replace existing files of this dataset, and discard a partial run that was made with other flags"""


def make_env(recipe, episode_length):
    import gymnasium
    import ogbench.manipspace  # noqa: F401  (registers the manipulation envs)

    return gymnasium.make(
        recipe.env_id,
        terminate_at_goal=False,
        mode="data_collection",
        max_episode_steps=episode_length,
    )


def make_oracles(env, args, recipe, markov):
    """The oracle for each kind of target, with generate_manipspace.py's settings."""
    if markov:
        from ogbench.manipspace.oracles.markov import (
            button_markov,
            cube_markov,
            drawer_markov,
            window_markov,
        )

        if not recipe.scene:
            return {"cube": cube_markov.CubeMarkovOracle(env=env, min_norm=args.min_norm)}
        return {
            # max_step=100 as OGBench passes it; the oracle's reset sets it back to 200 in ogbench 1.2.2
            "cube": cube_markov.CubeMarkovOracle(env=env, min_norm=args.min_norm, max_step=100),
            "button": button_markov.ButtonMarkovOracle(env=env, min_norm=args.min_norm),
            "drawer": drawer_markov.DrawerMarkovOracle(env=env, min_norm=args.min_norm),
            "window": window_markov.WindowMarkovOracle(env=env, min_norm=args.min_norm),
        }
    from ogbench.manipspace.oracles.plan import button_plan, cube_plan, drawer_plan, window_plan

    noise = dict(noise=args.noise, noise_smoothing=args.noise_smoothing)
    if not recipe.scene:
        return {"cube": cube_plan.CubePlanOracle(env=env, **noise)}
    return {
        "cube": cube_plan.CubePlanOracle(env=env, **noise),
        "button": button_plan.ButtonPlanOracle(env=env, **noise),
        "drawer": drawer_plan.DrawerPlanOracle(env=env, **noise),
        "window": window_plan.WindowPlanOracle(env=env, **noise),
    }


def episode_seed(seed, index, attempt):
    """A 32-bit seed per (--seed, episode index, attempt): episodes do not depend on each other, so a run resumes."""
    return int(np.random.SeedSequence([seed, index, attempt]).generate_state(1)[0])


def collect_episode(env, oracles, args, recipe, markov, seed):
    """One episode of the oracle, a new target each time it finishes; rows as OGBench stores them, and its counts.

    Row t holds the observation before action t, the action, terminal (the episode's last row) and the env state of
    that observation (qpos, qvel, button states). finished[kind] counts the subtasks of each kind the oracle finished,
    reached[kind] those whose target the env counted as reached (its success flag) on the step the oracle finished.
    """
    # the oracles draw their plans and noise from NumPy's global generator, as in OGBench's loop
    np.random.seed(seed)
    env.action_space.seed(seed)
    ob, info = env.reset(seed=seed)
    p_stack = np.random.uniform(*recipe.p_stack)
    action_noise = np.random.uniform(0, args.noise) * np.array([1, 1, 1, 3, 10]) if markov else None
    kind = info["privileged/target_task"]
    oracle = oracles[kind]
    oracle.reset(ob, info)
    rows = {key: [] for key in ("observations", "actions", "terminals", "qpos", "qvel")}
    if recipe.scene:
        rows["button_states"] = []
    finished, reached = dict.fromkeys(oracles, 0), dict.fromkeys(oracles, 0)
    done = False
    while not done:
        if np.random.rand() < args.p_random_action:
            action = env.action_space.sample()
        else:
            action = np.array(oracle.select_action(ob, info))
            if markov:
                action = action + np.random.normal(0, action_noise)
        action = np.clip(action, -1, 1)
        next_ob, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        if oracle.done:
            finished[kind] += 1
            # the success flag of the finished target, before the next one is drawn
            reached[kind] += bool(info["success"])
            # the next action still sees this step's info, with the old target: OGBench's loop does the same
            oracle_ob, oracle_info = env.unwrapped.set_new_target(p_stack=p_stack)
            kind = oracle_info["privileged/target_task"]
            oracle = oracles[kind]
            oracle.reset(oracle_ob, oracle_info)
        rows["observations"].append(ob)
        rows["actions"].append(action)
        rows["terminals"].append(done)
        # the state of `ob`, which the env saved before it stepped
        rows["qpos"].append(info["prev_qpos"])
        rows["qvel"].append(info["prev_qvel"])
        if recipe.scene:
            rows["button_states"].append(info["prev_button_states"])
        ob = next_ob
    dtypes = dict(terminals=bool, button_states=np.int64)  # OGBench's file dtypes; the rest float32
    arrays = {
        key: np.array(value, dtype=dtypes.get(key, np.float32)) for key, value in rows.items()
    }
    return arrays, finished, reached


def cube_out_of_view(qpos):
    """generate_manipspace.py's Scene health check: the cube went too far right, or too far left outside the drawer."""
    cube_xyz = qpos[:, 14:17]
    too_far_right = cube_xyz[:, 1] >= 0.29
    outside_drawer = (cube_xyz[:, 2] < 0.06) | (cube_xyz[:, 2] > 0.08)
    too_far_left = (cube_xyz[:, 1] <= -0.3) & outside_drawer
    return bool((too_far_right | too_far_left).any())


def save_atomically(path, write):
    """write(file) into a temporary file beside `path`, then rename it: `path` is whole or absent."""
    handle, temporary = tempfile.mkstemp(dir=os.path.dirname(path), prefix=".tmp-")
    try:
        with os.fdopen(handle, "wb") as file:
            write(file)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp's file is private; the data is not
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def episode_path(partial_dir, index):
    return os.path.join(partial_dir, f"episode-{index:06d}.npz")


def collect(args, recipe, markov, partial_dir, num_total):
    """Every episode not yet in partial_dir, each saved there once collected; returns the steps made in this run."""
    missing = [i for i in range(num_total) if not os.path.exists(episode_path(partial_dir, i))]
    if len(missing) < num_total:
        print(
            f"resuming {partial_dir}: {num_total - len(missing)} of {num_total} episodes are there"
        )
    if not missing:
        return 0, 0.0
    env = make_env(recipe, args.episode_length)
    oracles = make_oracles(env, args, recipe, markov)
    start, steps = time.time(), 0
    report_every = max(1, len(missing) // 20)  # about 20 progress lines
    for count, index in enumerate(missing, 1):
        attempt = 0
        while True:
            seed = episode_seed(args.seed, index, attempt)
            arrays, finished, reached = collect_episode(env, oracles, args, recipe, markov, seed)
            steps += len(arrays["terminals"])
            if not (recipe.scene and cube_out_of_view(arrays["qpos"])):
                break
            attempt += 1  # OGBench drops such an episode and collects another in its place
        counts = dict(
            finished=np.array([finished[k] for k in sorted(finished)]),
            reached=np.array([reached[k] for k in sorted(reached)]),
            kinds=np.array(sorted(finished)),
            redrawn=np.array(attempt),
        )
        save_atomically(
            episode_path(partial_dir, index), lambda f: np.savez_compressed(f, **arrays, **counts)
        )
        if count % report_every == 0 or count == len(missing):
            elapsed = time.time() - start
            eta = (len(missing) - count) * elapsed / count / 60
            print(
                f"{index + 1:,}/{num_total:,} episodes, {steps / elapsed:,.0f} steps/s, ETA {eta:.1f} min",
                flush=True,
            )
    return steps, time.time() - start


def write_npz(path, episode_files):
    """OGBench's file: the episodes' rows one after another, written key by key (one key's array in memory at a time)."""
    with np.load(episode_files[0]) as first:
        keys = [key for key in first.files if key not in COUNT_KEYS]

    def write(file):
        with zipfile.ZipFile(
            file, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True
        ) as archive:
            for key in keys:
                parts = []
                for episode_file in episode_files:
                    with np.load(episode_file) as episode:
                        parts.append(episode[key])
                with archive.open(f"{key}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.concatenate(parts), allow_pickle=False)

    save_atomically(path, write)


def quality_summary(episode_files, scene, steps, seconds):
    """Subtasks finished per 1,000 steps, the fraction reached (also per kind of target), redrawn episodes, speed."""
    finished, reached, total_steps, redrawn = {}, {}, 0, 0
    for episode_file in episode_files:
        with np.load(episode_file) as episode:
            for kind, done, hit in zip(episode["kinds"], episode["finished"], episode["reached"]):
                finished[str(kind)] = finished.get(str(kind), 0) + int(done)
                reached[str(kind)] = reached.get(str(kind), 0) + int(hit)
            total_steps += len(episode["terminals"])
            redrawn += int(episode["redrawn"])
    all_finished, all_reached = sum(finished.values()), sum(reached.values())
    line = (
        f"{all_finished:,} subtasks finished ({1000 * all_finished / total_steps:.1f} per 1,000 steps), "
        f"{all_reached / max(all_finished, 1):.1%} of them reached their target"
    )
    if scene:
        per_kind = ", ".join(
            f"{kind} {finished[kind]:,}"
            + (f" ({reached[kind] / finished[kind]:.0%})" if finished[kind] else "")
            for kind in finished
        )
        line += f" ({per_kind}); {redrawn} episodes redrawn (cube out of view)"
    if steps:
        line += f"; {steps / seconds:,.0f} steps/s ({steps:,} steps in {seconds:.0f} s)"
    return line


def settle_args(args):
    """Refuse bad flags, fill in OGBench's defaults; returns the recipe and whether the oracles are the markov ones."""
    if args.env not in DATASETS:
        fail(f"--env {args.env!r} is not a dataset this tool makes; valid: {', '.join(DATASETS)}")
    bounds = [("--num-episodes", args.num_episodes, 1), ("--num-val-episodes", args.num_val_episodes, 1),
              ("--episode-length", args.episode_length, 2), ("--noise", args.noise, 0),
              ("--noise-smoothing", args.noise_smoothing, 0), ("--min-norm", args.min_norm, 0),
              ("--p-random-action", args.p_random_action, 0), ("--seed", args.seed, 0)]  # fmt: skip
    for flag, value, low in bounds:
        if value is not None and not value >= low:  # NaN fails too
            fail(f"{flag} {value} must be >= {low}")
    if args.p_random_action is not None and not args.p_random_action <= 1:
        fail(f"--p-random-action {args.p_random_action} must be <= 1")
    base, dataset_type = args.env.rsplit("-", 2)[:2]
    recipe, markov = RECIPES[base], dataset_type == "noisy"
    if args.num_episodes is None:
        args.num_episodes = recipe.num_episodes
    if args.num_val_episodes is None:
        args.num_val_episodes = max(1, args.num_episodes // 10)
    if args.p_random_action is None:
        args.p_random_action = NOISY_P_RANDOM_ACTION if markov else 0.0
    return recipe, markov


def run_settings(args):
    """What the episodes are a function of: the flags but the output folder and --overwrite, and the versions."""
    settings = dataclasses.asdict(args)
    del settings["dataset_dir"], settings["overwrite"]
    return settings | {
        "ogbench": importlib.metadata.version("ogbench"),
        "mujoco": importlib.metadata.version("mujoco"),
    }


def prepare_partial_dir(args, partial_dir, settings):
    """The folder of finished episodes: resumed when its settings are these, refused (or with --overwrite discarded)
    otherwise."""
    settings_path = os.path.join(partial_dir, "settings.json")
    if os.path.isdir(partial_dir):
        try:
            with open(settings_path) as file:
                old = json.load(file)
        except (OSError, ValueError):
            old = None
        if old != settings:
            if not args.overwrite:
                changed = (
                    ", ".join(
                        f"{k} {old.get(k)!r} (now {v!r})"
                        for k, v in settings.items()
                        if old.get(k) != v
                    )
                    if isinstance(old, dict)
                    else "its settings.json is unreadable"
                )
                fail(
                    f"{partial_dir} holds a partial run with other flags: {changed}; pass --overwrite to discard it"
                )
            shutil.rmtree(partial_dir)
    if not os.path.isdir(partial_dir):
        os.makedirs(partial_dir)
        save_atomically(settings_path, lambda f: f.write(json.dumps(settings, indent=1).encode()))


if __name__ == "__main__":
    args = tyro.cli(Args)
    recipe, markov = settle_args(args)
    dataset_dir = os.path.abspath(os.path.expanduser(args.dataset_dir))
    train_path = os.path.join(dataset_dir, f"{args.env}.npz")
    val_path = os.path.join(dataset_dir, f"{args.env}-val.npz")
    partial_dir = os.path.join(dataset_dir, f"{args.env}.partial")
    existing = [path for path in (train_path, val_path) if os.path.exists(path)]
    if existing and not args.overwrite:
        fail(f"{' and '.join(existing)} exist; pass --overwrite to replace them")
    try:  # before an hour of collection, not after
        os.makedirs(dataset_dir, exist_ok=True)
        tempfile.TemporaryFile(dir=dataset_dir).close()
    except OSError as error:
        fail(f"cannot write under {dataset_dir} ({error.strerror}); pass another --dataset-dir")
    # states only, nothing renders: without this, glfw warns about the missing display
    os.environ.setdefault("MUJOCO_GL", "egl")
    # gymnasium warns that OGBench's float64 Box bounds become float32; nothing to act on
    warnings.filterwarnings("ignore", message=".*precision lowered by casting")
    prepare_partial_dir(args, partial_dir, run_settings(args))
    num_total = args.num_episodes + args.num_val_episodes
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # a scheduler's stop ends as Ctrl-C
    try:
        steps, seconds = collect(args, recipe, markov, partial_dir, num_total)
    except KeyboardInterrupt:
        kept = sum(os.path.exists(episode_path(partial_dir, i)) for i in range(num_total))
        print(
            f"interrupted: {kept} of {num_total} episodes are kept in {partial_dir}; "
            "run the same command again to go on from there"
        )
        sys.exit(130)
    episode_files = [episode_path(partial_dir, i) for i in range(num_total)]
    # the validation file first: the training file, which make_env_and_datasets reads first, comes last
    write_npz(val_path, episode_files[args.num_episodes :])
    write_npz(train_path, episode_files[: args.num_episodes])
    summary = quality_summary(episode_files, recipe.scene, steps, seconds)
    shutil.rmtree(partial_dir)
    rows = args.num_episodes * args.episode_length
    print(f"wrote {train_path} ({args.num_episodes:,} episodes, {rows:,} rows)")
    print(f"wrote {val_path} ({args.num_val_episodes:,} episodes)")
    print(f"quality: {summary}")
    if dataset_dir == os.path.abspath(os.path.expanduser(OGBENCH_DATASET_DIR)):
        print(
            f"ogbench.make_env_and_datasets({args.env!r}) reads them from there, with no download"
        )
    else:
        print(
            f"ogbench.make_env_and_datasets({args.env!r}, dataset_path={train_path!r}) reads them"
        )
