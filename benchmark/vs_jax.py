"""Side by side with a JAX worker of the official update: explore_baseline.py's update call and per-step pieces against
the same work in the official code's structure (flax `nn.vmap` ensemble, `lax.scan` over the UTD minibatches, optax).

Both sides are long-lived worker processes speaking one protocol: after warming up, a worker prints
`{"ready": true}`, then answers each stdin line `{"cmd": "time", "n": N, "what": PIECE}` with
`{"times": [seconds per call]}`. This file is the torch worker (`--role worker`) and the driver: it starts the JAX worker
(`--jax-worker`, by default benchmark/jax_rlpd_worker.py, the official update's structure in flax/optax; any script of the
same protocol can be passed instead; run by `--jax-python` with `worker scan`, the sizes passed as the environment
variables UTD, BATCH and WORKLOAD=all) and one torch worker per variant, pins them all to the same cores, and runs blocks
of calls round-robin, rotating the order every round, so that only one worker computes at a time and all see the same
load.
A ratio is a torch block's median over the JAX block's median of the same round; the table gives the median over rounds
(the first round dropped) with its range. `--end-to-end` adds `env_step`, one whole ExPLORe env step on each side as
its loop runs it (an action from the actor, a step of OGBench's ant, the buffer write, then every learning piece):
the ratio a user sees during training (logging and evaluation episodes left out).

    python benchmark/vs_jax.py --jax-python JAXVENV/bin/python --jax-worker benchmark/jax_rlpd_worker.py --threads 1 --utd 2 20

JAXVENV is a venv with jax 0.4.30, flax 0.10.0, optax 0.2.3 and numpy 1.26.4 (benchmark/jax_rlpd_worker.py says how to
make one); `--jax-worker` may be left out, this is its default.

Pieces: `update` (one update call: UTD critic steps, one actor and one temperature step), `rnd_reward` (the RND bonus on
the online and the offline half of a batch), `rm_mask` (the reward model's mask on the offline half), `rm_update` (the
reward model's UTD steps on the online half), `rnd_update` (one RND step on the newest transition), `sample` (one
action for the env). ExPLORe runs each once per env step, so their sum is the learning cost of one env step. SUPE's high
level (skill dimension 8, the same sizes) runs, once per skill, 4 update calls with their bonuses and masks, and the rest
once: that weighted sum is its row.
"""

import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Literal, Optional

import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task and run modules the scripts import
from experiment import check_writable, cpu_description  # noqa: E402  (the CPU's model and ISA flags)

JAX_WORKER = Path(__file__).resolve().parent / "jax_rlpd_worker.py"
PIECES = ["update", "rnd_reward", "rm_mask", "rm_update", "rnd_update", "sample"]
Variant = Literal["eager", "compile", "eager-bf16", "compile-bf16"]
STEP = "all six: one ExPLORe env step's learning"
# SUPE's high level, once per skill (4 env steps): 4 update calls, each with its RND bonuses and reward-model mask, then
# one reward-model update, one RND step and one skill sampled; its sizes are the same (29-dim state, 8-dim skill)
SUPE_STEP = "SUPE: one high-level step's learning"
# --end-to-end: the step as explore_baseline.py's loop runs it, the env and the buffer write included
END_TO_END = "env_step"
SUPE_COUNTS = dict(update=4, rnd_reward=4, rm_mask=4, rm_update=1, rnd_update=1, sample=1)


@dataclass
class Args:
    role: Literal["driver", "worker"] = "driver"
    """driver: run the comparison; worker: one torch worker (started by the driver)"""
    jax_python: Optional[str] = None
    """the python of a venv with jax/flax/optax (driver)"""
    jax_worker: str = str(JAX_WORKER)
    """the JAX timing worker script (driver): benchmark/jax_rlpd_worker.py, or another of the same protocol"""
    threads: int = 1
    """threads of every worker (1: pinned to the last core; 2: both cores)"""
    utd: List[int] = field(default_factory=lambda: [2, 20])
    """UTD ratios to compare, one campaign each"""
    variants: List[Variant] = field(default_factory=lambda: ["eager", "compile"])
    """torch variants: eager (the default path), compile (--compile yes), and either with a -bf16 suffix
    (--matmul-precision bf16: bfloat16 products, float32 sums; without it the default, float32 on CPU)"""
    rounds: int = 6
    """interleaved rounds per campaign (the first dropped)"""
    calls: int = 3
    """calls per worker per piece per round (update); the cheap pieces get 10x as many"""
    batch_size: int = 256
    """critic minibatch (the paper's)"""
    out: str = "docs/benchmarks/vs_jax"
    """output path without extension (.md and .json)"""
    variant: Variant = "eager"
    """worker: the variant it runs"""
    utd_ratio: int = 20
    """worker: its UTD ratio"""
    end_to_end: bool = False
    """also time `env_step`, one whole ExPLORe env step on each side: acting, a step of OGBench's ant,
    the buffer write and every learning piece (the JAX venv then needs ogbench, see its worker)"""


def torch_worker(args):
    """The same work as the JAX worker, with explore_baseline.py's own modules and functions."""
    import torch

    torch.set_num_threads(args.threads)
    spec = importlib.util.spec_from_file_location("explore_baseline", REPO / "explore_baseline.py")
    explore = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(explore)
    obs_dim, action_dim, hidden_dim, num_qs = 29, 8, 256, 10  # AntMaze, the paper's networks
    settings = explore.Args(
        batch_size=args.batch_size, utd_ratio=args.utd_ratio, num_qs=num_qs, num_min_qs=1
    )
    settings.target_entropy = -action_dim / 2
    torch.manual_seed(0)
    agent = explore.RLPDAgent(obs_dim, action_dim, hidden_dim, num_qs, 0.05)
    optimizers = agent.make_optimizers(settings)
    loss_fns = explore.compile_loss_fns("yes" if args.variant.startswith("compile") else "no", 0)
    explore.set_matmul_precision(
        "bf16" if args.variant.endswith("-bf16") else "tf32", torch.device("cpu")
    )
    rnd = explore.RND(obs_dim, action_dim, hidden_dim, 2.0)
    rnd_optimizer = torch.optim.Adam(rnd.predictor.parameters(), lr=3e-4, fused=True)
    reward_model = explore.RewardModel(obs_dim, action_dim, hidden_dim)
    rm_optimizer = torch.optim.Adam(reward_model.parameters(), lr=3e-4, fused=True)
    rows, half = args.batch_size * args.utd_ratio, args.batch_size * args.utd_ratio // 2
    buffer = explore.ReplayBuffer(obs_dim, action_dim, 4 * rows, "cpu")
    buffer.extend(
        observations=torch.randn(4 * rows, obs_dim).numpy(),
        actions=(torch.rand(4 * rows, action_dim) * 2 - 1).numpy(),
        rewards=-torch.ones(4 * rows).numpy(),
        masks=torch.ones(4 * rows).numpy(),
        next_observations=torch.randn(4 * rows, obs_dim).numpy(),
    )
    one_obs = torch.randn(1, obs_dim)

    # sampling the batch from the buffer is part of the call, as the JAX side's transfer is
    def update():
        explore.rlpd_update(agent, optimizers, buffer.sample(rows), settings, loss_fns)

    def rnd_reward():
        batch = buffer.sample(rows)
        rnd.bonus(batch.observations[:half], batch.actions[:half])  # the online half
        rnd.bonus(batch.observations[half:], batch.actions[half:])  # the offline half

    def rm_mask():
        batch = buffer.sample(half)
        # the default `min` label needs the mask only
        reward_model.mask(batch.observations, batch.actions)

    def rm_update():
        explore.update_reward_model(reward_model, rm_optimizer, buffer.sample(half), args.utd_ratio)

    def rnd_update():
        batch = buffer.sample(1)
        loss = rnd.error(batch.observations, batch.actions).mean()
        rnd_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        rnd_optimizer.step()

    def sample():
        with torch.no_grad():
            agent.actor.sample(one_obs)[0][0].numpy()

    pieces = dict(
        update=update,
        rnd_reward=rnd_reward,
        rm_mask=rm_mask,
        rm_update=rm_update,
        rnd_update=rnd_update,
    )
    pieces["sample"] = sample
    if args.end_to_end:
        from ogbench.locomaze.ant import AntEnv

        env = AntEnv(render_mode=None)
        live = {"obs": env.reset(seed=0)[0], "step": 0}

        def env_step():  # explore_baseline.py's loop: act, step the env, store, then learn
            obs = torch.as_tensor(live["obs"], dtype=torch.float32)[None]
            with torch.no_grad():
                action = agent.actor.sample(obs)[0][0].numpy()
            next_obs, reward, terminated, truncated, _ = env.step(action)
            buffer.add(live["obs"], action, reward - 1.0, 1.0 - float(terminated), next_obs)
            live.update(obs=next_obs, step=live["step"] + 1)
            if terminated or live["step"] == 1000:
                live.update(obs=env.reset()[0], step=0)
            for piece in (rnd_reward, rm_mask, update, rm_update, rnd_update):
                piece()

        pieces["env_step"] = env_step
    for piece in pieces.values():
        for _ in range(3):
            piece()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        command = json.loads(line)
        if command["cmd"] == "quit":
            break
        piece, times = pieces[command["what"]], []
        for _ in range(command["n"]):
            start = time.perf_counter()
            piece()
            times.append(time.perf_counter() - start)
        print(json.dumps({"times": times}), flush=True)


class Worker:
    def __init__(self, name, command, env):
        self.name = name
        self.process = subprocess.Popen(
            command, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        while True:  # skip anything printed before the ready line
            line = self.process.stdout.readline()
            if not line:
                raise SystemExit(
                    f"error: the {name} worker exited before it was ready ({' '.join(command)})"
                )
            if line.startswith("{") and json.loads(line).get("ready"):
                break

    def time(self, piece, n):
        self.process.stdin.write(json.dumps({"cmd": "time", "n": n, "what": piece}) + "\n")
        self.process.stdin.flush()
        return json.loads(self.process.stdout.readline())["times"]

    def close(self):
        self.process.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
        self.process.stdin.flush()
        self.process.wait()


def campaign(args, utd):
    """One UTD ratio: every worker started one at a time (each compiles alone), then interleaved rounds."""
    cores = str(os.cpu_count() - 1) if args.threads == 1 else f"0-{args.threads - 1}"
    pin = ["taskset", "-c", cores]
    threads = str(args.threads)
    env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
    xla = (
        "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        if args.threads == 1
        else ""
    )
    jax_env = {
        **env,
        "UTD": str(utd),
        "BATCH": str(args.batch_size),
        "WORKLOAD": "all",
        "XLA_FLAGS": xla,
        "END_TO_END": str(int(args.end_to_end)),
    }
    started = time.time()
    workers = [Worker("JAX", [*pin, args.jax_python, args.jax_worker, "worker", "scan"], jax_env)]
    print(f"UTD {utd}: the JAX worker is ready after {time.time() - started:.0f} s", flush=True)
    for variant in args.variants:
        started = time.time()
        own = [
            *pin,
            sys.executable,
            __file__,
            "--role",
            "worker",
            "--variant",
            variant,
            "--utd-ratio",
            str(utd),
        ]
        own += ["--threads", threads, "--batch-size", str(args.batch_size)]
        own += ["--end-to-end"] if args.end_to_end else []
        workers.append(Worker(f"torch {variant}", own, env))
        print(
            f"UTD {utd}: the torch {variant} worker is ready after {time.time() - started:.0f} s",
            flush=True,
        )
    pieces = PIECES + ([END_TO_END] if args.end_to_end else [])
    blocks = {(worker.name, piece): [] for worker in workers for piece in pieces}
    for round_index in range(args.rounds):
        shift = round_index % len(workers)
        for piece in pieces:
            n = args.calls if piece in ("update", END_TO_END) else 10 * args.calls
            for worker in workers[shift:] + workers[:shift]:
                blocks[(worker.name, piece)].append(statistics.median(worker.time(piece, n)))
        update_ms = ", ".join(
            f"{w.name} {blocks[(w.name, 'update')][-1] * 1e3:.0f} ms" for w in workers
        )
        print(f"UTD {utd} round {round_index + 1}/{args.rounds}: update {update_ms}", flush=True)
    for worker in workers:
        worker.close()
    # one ExPLORe env step does each piece once: its cost is their sum, round by round
    for worker in workers:
        rounds = range(args.rounds)
        blocks[(worker.name, STEP)] = [
            sum(blocks[(worker.name, piece)][r] for piece in PIECES) for r in rounds
        ]
        weighted = [
            sum(n * blocks[(worker.name, piece)][r] for piece, n in SUPE_COUNTS.items())
            for r in rounds
        ]
        blocks[(worker.name, SUPE_STEP)] = weighted
    rows = []
    for piece in pieces + [STEP, SUPE_STEP]:
        reference = blocks[("JAX", piece)][1:]
        for worker in workers:
            own = blocks[(worker.name, piece)][1:]
            ratios = [mine / theirs for mine, theirs in zip(own, reference)]
            rows.append(dict(utd=utd, piece=piece, worker=worker.name, median_ms=statistics.median(own) * 1e3,
                             ratio=statistics.median(ratios), low=min(ratios), high=max(ratios)))  # fmt: skip
    return rows


def driver(args):
    if not args.jax_python:
        raise SystemExit("error: pass --jax-python (the python of a venv with jax, flax and optax)")
    for path in (args.jax_python, args.jax_worker):
        if not os.path.exists(path):
            raise SystemExit(f"error: {path} does not exist")
    if args.threads not in (1, 2) or args.rounds < 2 or args.calls < 1:
        raise SystemExit("error: --threads must be 1 or 2, --rounds at least 2, --calls at least 1")
    rows = [row for utd in args.utd for row in campaign(args, utd)]
    versions = subprocess.run([args.jax_python, "-c", "import jax, flax, optax; print(jax.__version__, flax.__version__, "
                               "optax.__version__)"], capture_output=True, text=True).stdout.split()  # fmt: skip
    import torch

    command = "python benchmark/vs_jax.py " + " ".join(
        arg if not arg.startswith("/") else "..." + arg[arg.rfind("/") :] for arg in sys.argv[1:]
    )
    lines = [
        f"# explore_baseline.py against the official update's structure in JAX, {args.threads} thread(s) each",
        "",
        f"`{command}`",
        "",
        f"torch {torch.__version__}; jax {' / flax '.join(versions[:2])} / optax {versions[2] if len(versions) > 2 else '?'};"
        f" {cpu_description()}, {os.cpu_count()} CPUs; AntMaze sizes (obs 29, action 8), 10 LayerNorm critics of 3x256, "
        f"batch {args.batch_size}, one random target critic; {args.rounds - 1} timed rounds, the first dropped. "
        "Ratio: torch time over JAX time, the median of the per-round ratios [min-max]; below 1 is faster than JAX.",
        "",
        "| UTD | piece | JAX ms | "
        + " | ".join(f"torch {v} ms | ratio" for v in args.variants)
        + " |",
        "|-|-|-|" + "-|-|" * len(args.variants),
    ]
    for utd in args.utd:
        for piece in PIECES + [STEP, SUPE_STEP] + ([END_TO_END] if args.end_to_end else []):
            cells = {
                row["worker"]: row for row in rows if row["utd"] == utd and row["piece"] == piece
            }
            own = " | ".join(
                f"{cells[f'torch {v}']['median_ms']:.2f} | {cells[f'torch {v}']['ratio']:.2f} "
                f"[{cells[f'torch {v}']['low']:.2f}-{cells[f'torch {v}']['high']:.2f}]"
                for v in args.variants
            )
            lines.append(f"| {utd} | {piece} | {cells['JAX']['median_ms']:.2f} | {own} |")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + ".md").write_text("\n".join(lines) + "\n")
    Path(args.out + ".json").write_text(
        json.dumps({"command": command, "threads": args.threads, "rows": rows}, indent=1)
    )
    print("\n".join(lines))


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_writable(args.out)
    torch_worker(args) if args.role == "worker" else driver(args)
