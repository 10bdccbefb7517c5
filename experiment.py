"""What every run of the four method scripts does the same way, so that each script holds only its method: refuse a bad
flag in one line, open the run folder and its TensorBoard writer, write and read checkpoints and skill files, evaluate a
policy, and log the losses and the progress line. What a checkpoint holds is the method's own state: each script
builds that dict itself.

Checkpoints and skill files hold tensors and plain Python values only, and are read with `torch.load(weights_only=True)`:
a file handed to --resume or --skill-checkpoint cannot run code.
"""

import dataclasses
import importlib.metadata
import importlib.util
import os
import platform
import shlex
import signal
import sys
import time

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter

from tasks import episode_seed, episode_success, fail, make_env

# bumped whenever the saved state changes: an older checkpoint is refused by name, not by KeyError
CHECKPOINT_FORMAT = 4
# flags a resumed run may change: they do not alter what the run computes
RESUME_MAY_DIFFER = set(
    "resume total_timesteps checkpoint_frequency track wandb_project_name wandb_entity capture_video"
    " save_model compile matmul_precision cuda".split()
)
# the ranges of the flags every script has (see check_flags)
COMMON_FLAG_RANGES = {
    "[0, 4294967295]": "seed",
    "[1, inf)": "eval_frequency eval_episodes",
    "[0, inf)": "checkpoint_frequency",
}
WRITABLE = "start the run from a writable directory"
# recorded in every run
LIBRARIES = ("torch", "gymnasium", "gymnasium-robotics", "mujoco", "minari")
# the path and step of the newest checkpoint this process wrote, for the interruption line
newest_checkpoint = {}


def check_flags(args, ranges):
    """Refuse a numeric flag outside the interval of values that mean something (NaN and inf included).
    `ranges` maps an interval to the names of the flags it bounds; None always means "the default"."""
    for interval, fields in [*COMMON_FLAG_RANGES.items(), *ranges.items()]:
        low, high = (float(bound) for bound in interval[1:-1].split(","))
        for field in fields.split():
            value = getattr(args, field)
            above = value is None or (low <= value if interval[0] == "[" else low < value)
            below = value is None or (value <= high if interval[-1] == "]" else value < high)
            if not (above and below):
                fail(f"--{field.replace('_', '-')} {value} is outside {interval}")
    if args.num_min_qs is not None and args.num_min_qs > args.num_qs:
        fail(f"--num-min-qs {args.num_min_qs} exceeds --num-qs {args.num_qs}")
    # a minibatch's split must give each source it names a row
    offline_ratio = getattr(args, "offline_ratio", 0.0)
    offline_rows = round(args.batch_size * offline_ratio)
    if (offline_ratio > 0 and offline_rows == 0) or (
        offline_ratio < 1 and offline_rows == args.batch_size
    ):
        split = f"--offline-ratio {offline_ratio} of --batch-size {args.batch_size}"
        fail(f"{split} leaves no offline or no online row")
    if args.dataset_id is not None and args.dataset_path is not None:
        fail("--dataset-id and --dataset-path both name the offline data: pass one")
    if os.sep in args.exp_name or args.exp_name in ("", ".", ".."):
        why = "it becomes part of the run folder's name"
        fail(f"--exp-name {args.exp_name!r} must be a plain name: {why}")
    for flag, module in (("--track", "wandb"), ("--capture-video", "moviepy")):
        if getattr(args, flag[2:].replace("-", "_")) and importlib.util.find_spec(module) is None:
            fail(f"{flag} needs {module}: pip install {module}")


def check_skill_horizon(task, horizon):
    """A skill ends where an episode may end: H must divide the task's episode length."""
    if task.max_episode_steps % horizon:
        episode = f"the episode length {task.max_episode_steps} of {task.name}"
        fail(f"--skill-horizon {horizon} does not divide {episode}")


def numpy_rng_state():
    """NumPy's global generator state as plain values and a tensor (what the safe loader accepts)."""
    name, keys, position, has_gauss, gaussian = np.random.get_state()
    state = dict(name=name, keys=torch.from_numpy(keys.astype(np.int64)), position=int(position))
    return state | dict(has_gauss=has_gauss, cached_gaussian=gaussian)


def set_numpy_rng_state(state):
    keys = state["keys"].numpy().astype(np.uint32)
    np.random.set_state(
        (state["name"], keys, state["position"], state["has_gauss"], state["cached_gaussian"])
    )


def save_checkpoint(path, state):
    """Write atomically (a run killed while saving keeps its previous checkpoint). `state` names its script."""
    torch.save({"format": CHECKPOINT_FORMAT, **state}, path + ".tmp")
    os.replace(path + ".tmp", path)
    offline = state.get("phase") == "offline"
    where = (
        f"offline step {state['offline_step']}" if offline else f"env step {state['global_step']}"
    )
    newest_checkpoint.update(path=path, step=where)


def load_checkpoint(path, script, args):
    """The checkpoint at `path` (None: no resume) if this script wrote it with this run's settings; anything
    else is refused, naming every field that differs."""
    if path is None:
        return None
    if not os.path.isfile(path):
        fail(f"--resume {path} does not exist")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    # a damaged file, an older format, or one that would run code when unpickled
    except Exception as error:
        reason = str(error).strip().splitlines()[0][:200] if str(error).strip() else ""
        loader = "the safe loader, which refuses anything that holds code"
        fail(f"cannot read checkpoint {path} with {loader}: {reason or type(error).__name__}")
    if not isinstance(checkpoint, dict) or "run_name" not in checkpoint:
        skills = isinstance(checkpoint, dict) and "skills" in checkpoint
        hint = "; it holds pretrained skills: pass it as --skill-checkpoint" * skills
        fail(f"{path} is not a run checkpoint{hint}")
    if checkpoint.get("script") != script:
        writer = checkpoint.get("script", "an older version of these scripts")
        hint = "resume it with the script that made it"
        fail(f"checkpoint {path} was written by {writer}, not by {script}: {hint}")
    if checkpoint.get("format") != CHECKPOINT_FORMAT:
        found = f"checkpoint {path} has format {checkpoint.get('format')}"
        fail(f"{found}; this {script} reads format {CHECKPOINT_FORMAT}")
    run_dir = f"runs/{checkpoint['run_name']}"
    if os.path.exists(run_dir) and not os.path.samefile(
        os.path.dirname(os.path.abspath(path)), run_dir
    ):
        copy = f"{run_dir} here is another copy of the checkpoint's run"
        fail(f"{copy}: resume from {run_dir}/checkpoint.pt")
    saved = checkpoint["args"]
    changes = [
        f"{field} {saved.get(field)!r} (this run: {value!r})"
        for field, value in vars(args).items()
        if field not in RESUME_MAY_DIFFER and saved.get(field) != value
    ]
    if changes:
        hint = "resume with the original run's flags"
        fail(f"checkpoint {path} was made with other flags: {'; '.join(changes)}; {hint}")
    return checkpoint


def on_the_checkpoints_ant(task, env, resumed):
    """The task and env a resumed run goes on with: on the ant its checkpoint names, which its data
    picked (an online resume of a skill script may read no data that would pick it again)."""
    if resumed.get("ant", task.ant) == task.ant:
        return task, env
    task = dataclasses.replace(task, ant=resumed["ant"])
    return task, make_env(task)


def open_run(args, run_name, resuming, purge_step, device):
    """The run folder and its TensorBoard writer (and wandb with --track), with every flag and the library versions as a
    table. A new run never writes into an existing folder: the folder is created atomically, so two runs started in the
    same second with the same name and seed cannot share one. A resume drops what the killed run logged after the
    checkpoint. From here on, Ctrl-C or SIGTERM ends the run with one line: what was saved and how to resume."""
    run_dir = f"runs/{run_name}"
    if not resuming:
        try:
            os.makedirs("runs", exist_ok=True)
            os.mkdir(run_dir)
        except OSError as error:
            # another run's, or one started in the same second with this name and seed
            if os.path.isdir(run_dir):
                hint = f"pass another --exp-name or --seed, or --resume {run_dir}/checkpoint.pt"
                fail(f"{run_dir} exists already: {hint}")
            fail(f"cannot create the run folder {run_dir}: {error.strerror}; {WRITABLE}")
    if args.track:
        import wandb

        project = dict(project=args.wandb_project_name, entity=args.wandb_entity, name=run_name)
        wandb.init(
            **project, sync_tensorboard=True, config=vars(args), save_code=True, resume="allow"
        )
    try:
        writer = SummaryWriter(run_dir, purge_step=purge_step)
    except OSError as error:
        fail(f"cannot write the run folder {run_dir}: {error.strerror}; {WRITABLE}")
    # the script and its flags, a line per start (tools read it)
    with open(f"{run_dir}/command.txt", "a") as file:
        file.write(shlex.join(["python", *sys.argv]) + "\n")
    versions = {f"version/{name}": importlib.metadata.version(name) for name in LIBRARIES}
    # speed and the last bits of float32 results depend on the CPU and the kernels torch picked for it
    machine = {
        "machine/cpu": cpu_description(),
        "machine/torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }
    settings = vars(args) | versions | machine
    table = "\n".join(f"|{key}|{value}|" for key, value in settings.items())
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + table)
    print(f"device: {device}, run: {run_dir}")
    explain_interruptions(run_dir, args.checkpoint_frequency, args.resume)
    return writer


def cpu_description():
    """The CPU's model, family and the ISA flags that decide its GEMM kernels (Linux's /proc/cpuinfo)."""
    if not os.path.exists("/proc/cpuinfo"):
        return platform.processor() or platform.machine()
    with open("/proc/cpuinfo") as file:
        first = file.read().split("\n\n")[0].splitlines()
    info = {key.strip(): value.strip() for key, value in (line.split(":", 1) for line in first)}
    wanted = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")
    flags = [flag for flag in wanted if flag in info.get("flags", "").split()]
    family = f"family {info.get('cpu family')} model {info.get('model')}"
    return f"{info.get('model name')} ({family}; {' '.join(flags) or 'no AVX2'})"


def explain_interruptions(run_dir, checkpoint_frequency, resumed_from=None):
    """Ctrl-C or SIGTERM (a scheduler's stop) end the run with one line, instead of a traceback from wherever it was."""

    def stop(signum, frame):
        raise KeyboardInterrupt

    def hook(kind, error, trace):
        if not issubclass(kind, KeyboardInterrupt):
            return default_hook(kind, error, trace)
        saved = what_was_saved(run_dir, checkpoint_frequency, resumed_from)
        print(f"interrupted: {saved}", file=sys.stderr)
        wandb = sys.modules.get("wandb")
        # wandb's own hook is replaced: mark the run as stopped
        if wandb is not None and wandb.run is not None:
            wandb.run.finish(exit_code=130)

    default_hook, sys.excepthook = sys.excepthook, hook
    signal.signal(signal.SIGTERM, stop)


def what_was_saved(run_dir, checkpoint_frequency, resumed_from=None):
    """The newest checkpoint and the command that resumes from it, or that there is none; and the skills, if saved."""
    skills = f"{run_dir}/skills.pt"
    kept = f"; {skills} is kept (pass it as --skill-checkpoint)" if os.path.exists(skills) else ""
    path = newest_checkpoint.get("path") or f"{run_dir}/checkpoint.pt"
    path = path if os.path.exists(path) or not resumed_from else resumed_from
    if not os.path.exists(path):
        if checkpoint_frequency == 0:
            return f"no checkpoint: checkpointing is off (--checkpoint-frequency 0){kept}"
        return f"no checkpoint yet: the first comes after {checkpoint_frequency} steps (--checkpoint-frequency){kept}"
    # the original command, no earlier --resume
    argv = [flag for flag in sys.argv if not flag.startswith("--resume=")]
    if "--resume" in argv:
        del argv[argv.index("--resume") : argv.index("--resume") + 2]
    where = newest_checkpoint.get("step", "saved before this start")
    return f"{path} ({where}){kept}; resume with: python {shlex.join([*argv, '--resume', path])}"


def save_skills(path, kind, settings, args, skills):
    saved = dict(kind=kind, settings=settings, args=vars(args), skills=skills.state_dict())
    torch.save(saved, path)
    print(f"skills saved to {path} (reuse them with --skill-checkpoint {path})")


def load_skills(path, skills, kind, expected):
    """Load a skills.pt into `skills`, refusing one of another kind, made for another maze or with other settings."""
    if not os.path.isfile(path):
        fail(f"--skill-checkpoint {path} does not exist")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        hint = "a run's checkpoint.pt goes to --resume instead"
        fail(f"{path} is not a skills.pt ({type(error).__name__}); {hint}")
    if not isinstance(saved, dict) or "skills" not in saved or "settings" not in saved:
        run = isinstance(saved, dict) and "run_name" in saved
        holds = "it holds no skills"
        if run:
            holds = "it is a run's checkpoint.pt, which goes to --resume"
        fail(f"{path} is not a skills.pt: {holds}")
    if saved.get("kind") != kind:
        holds = f"skill checkpoint {path} holds {saved.get('kind', 'unlabelled')} skills"
        fail(f"{holds}; this script needs {kind} ones")
    for field, value in expected.items():
        if saved["settings"].get(field) != value:
            # the layout itself is a long tuple: name the maze the run asks for
            if field == "skill_maze":
                fail(
                    f"skill checkpoint {path} was made for another maze or ant (--ant) than this run's"
                )
            made = f"{field}={saved['settings'].get(field)!r}"
            fail(f"skill checkpoint {path} was made for {made}; this run needs {field}={value!r}")
    skills.load_state_dict(saved["skills"])


def check_writable(path, flag="--out"):
    """Refuse an output path that cannot be written, before any work is done: the nearest folder of it that exists
    must be a writable folder (a tool's output is written only at its end)."""
    target = os.path.abspath(path)
    existing = target
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    folder = existing if existing != target or os.path.isdir(target) else os.path.dirname(target)
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        fail(f"{flag} {path} cannot be written: {folder} is not a writable folder")


def next_multiple(step, every):
    """The first multiple of `every` after `step` (never, if `every` is 0): when the next evaluation or
    checkpoint is due, as skills move the step on by several env steps at a time."""
    return (step // every + 1) * every if every else float("inf")


@torch.no_grad()
def evaluate(task, env, policy, num_episodes, seed):
    """Run `num_episodes` episodes with `policy(obs, step_in_episode) -> action`; return the returns,
    lengths and successes. Episode i is reset with episode_seed(seed, i): each round passes its own seed."""
    returns, lengths, successes = [], [], []
    for episode in range(num_episodes):
        obs, _ = env.reset(seed=episode_seed(seed, episode))
        done, episode_return, length, success = False, 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs, length))
            episode_return, length = episode_return + float(reward), length + 1
            success = success or episode_success(task, info)
            done = terminated or truncated
        returns.append(episode_return)
        lengths.append(length)
        successes.append(float(success))
    return np.array(returns), np.array(lengths), np.array(successes)


class OfflineProgress:
    """The offline phase's report: every `log_frequency` steps the losses and the step time go to
    runs/<run>/pretraining and to a console line (a loss that is not finite stops the run), and
    `save_checkpoint` writes a checkpoint that resumes pretraining."""

    def __init__(self, args, run_name, script, first_step, log_frequency):
        purge_step = first_step if first_step > 1 else None
        self.writer = SummaryWriter(f"runs/{run_name}/pretraining", purge_step=purge_step)
        self.run = dict(script=script, args=vars(args), run_name=run_name)
        self.args, self.log_frequency, self.last_time = args, log_frequency, time.time()

    def log(self, step, losses):
        total = self.args.offline_steps
        if step % self.log_frequency and step != total:
            return
        step_time = (time.time() - self.last_time) / (
            step % self.log_frequency or self.log_frequency
        )
        line = f"offline step {step}/{total}"
        for name, loss in losses.items():
            if not np.isfinite(loss.item()):
                fail(f"offline/{name} is {loss.item()} at offline step {step}")
            self.writer.add_scalar(f"offline/{name}", loss.item(), step)
            line += f"  {name} {loss.item():.3f}"
        self.writer.add_scalar("offline/step_time", step_time, step)
        eta = (total - step) * step_time / 3600
        print(f"{line}  {step_time * 1e3:.0f} ms/step  ETA {eta:.2f} h", flush=True)
        self.last_time = time.time()

    def save_checkpoint(self, step, state):
        path = f"runs/{self.run['run_name']}/checkpoint.pt"
        phase = dict(phase="offline", global_step=0, offline_step=step)
        save_checkpoint(path, self.run | phase | state)


class Progress:
    """What a run reports as it goes: every 100 env steps the newest losses and charts/SPS, every 1,000 a console line.
    A loss that is not finite stops the run with its state saved. The ETA comes from the speed since this process's
    first update: the warm-up before --learning-starts runs many times faster than learning."""

    def __init__(self, writer, args, run_name, start_step):
        self.writer, self.args, self.run_dir = writer, args, f"runs/{run_name}"
        self.start_time, self.start_step = time.time(), start_step
        self.last_line = (self.start_time, start_step)  # time and step of the last console line
        self.learning_since = None  # time and step of this process's first update
        if 0 < args.total_timesteps <= args.learning_starts:
            never = f"--learning-starts {args.learning_starts} is not below --total-timesteps {args.total_timesteps}"
            print(f"note: {never}: this run acts at random throughout and never learns")

    def log(self, step_before, step, losses, checkpoint_state, last_eval_success, first_goal_step):
        """After an env step (or a skill of several) from `step_before` to `step`."""
        args, writer, learning = self.args, self.writer, step_before >= self.args.learning_starts
        if learning and self.learning_since is None:
            self.learning_since = (time.time(), step_before)
        if step // 100 > step_before // 100:
            for name, value in losses.items() if learning else ():
                value = value.item()
                if not np.isfinite(value):
                    path = f"{self.run_dir}/checkpoint_nonfinite.pt"
                    save_checkpoint(path, checkpoint_state(step))
                    fail(f"losses/{name} is {value} at env step {step}; state saved to {path}")
                writer.add_scalar(f"losses/{name}", value, step)
            writer.add_scalar(
                "charts/SPS", (step - self.start_step) / (time.time() - self.start_time), step
            )
        if step // 1000 > step_before // 1000 or step >= args.total_timesteps:
            now, (last_time, last_step) = time.time(), self.last_line
            self.last_line = (now, step)
            if self.learning_since is None:
                eta = f"warm-up, learning from step {args.learning_starts}"
            elif now - self.learning_since[0] < 1.0:
                eta = "ETA pending (learning just started)"
            else:
                speed = (step - self.learning_since[1]) / (now - self.learning_since[0])
                eta = f"ETA {max(args.total_timesteps - step, 0) / speed / 3600:.2f} h"
            sps = (step - last_step) / (now - last_time)
            line = f"step {step}/{args.total_timesteps}  SPS {sps:.1f}  {eta}  last eval success {last_eval_success:.2f}"
            print(f"{line}  first goal {first_goal_step}", flush=True)

    def done(self, step, last_eval_success, first_goal_step, skill_horizon=1):
        past, why = step - self.args.total_timesteps, ""
        if 0 < past < skill_horizon:
            why = f" ({past} past --total-timesteps: the last skill's {skill_horizon} steps run whole)"
        elif past > 0:
            why = f" (resumed from a checkpoint past --total-timesteps {self.args.total_timesteps})"
        final = (
            f"final eval success {last_eval_success:.2f}, first goal at env step {first_goal_step}"
        )
        print(f"done at env step {step}{why}: {final}")
