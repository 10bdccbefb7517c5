"""Side by side with a JAX worker of the official skill-VAE step: one step of supe.py's skill pretraining (a random batch
of segments drawn as `pretrain_skills` draws it, `vae_loss`, backward, Adam) against OPAL's `update_vae` in the
official code's structure (flax `GRUCell` under `nn.scan`, optax Adam, the step jitted; benchmark/jax_vae_worker.py).

The design is benchmark/vs_jax.py's, whose worker protocol and `Worker` class this file uses: this file is the driver
and the torch worker (`--role worker`). The driver starts the JAX worker (run by `--jax-python`, the sizes passed as
environment variables) and the torch worker, one at a time, pins both to the same cores, and runs blocks of calls
round-robin, rotating the order every round, so that only one worker computes at a time and both see the same load.
A ratio is the torch block's median over the JAX block's median of the same round; the table gives the median over
rounds (the first round dropped) with its range.

    python benchmark/vae_vs_jax.py --jax-python JAXVENV/bin/python --threads 1

Pieces: `vae_step` (one pretraining step, the batch draw included) and `sample` (the batch draw alone: both draw
without replacement as the reference does, the JAX side with numpy's `choice(replace=False)` as the reference's chunk
sampler, which permutes every segment start, supe.py with `draw_distinct`, which redraws the rare duplicates).
Both draw from the same synthetic data set of `--dataset-size` transitions (AntMaze's D4RL sets hold about 1M).
"""

import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import tyro
from vs_jax import Worker

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task module the scripts import
from experiment import check_writable, cpu_description  # noqa: E402

JAX_WORKER = Path(__file__).resolve().parent / "jax_vae_worker.py"
PIECES = ["vae_step", "sample"]
EPISODE = 1000  # steps per synthetic episode (AntMaze's); segments stay inside one


@dataclass
class Args:
    role: Literal["driver", "worker"] = "driver"
    """driver: run the comparison; worker: the torch worker (started by the driver)"""
    jax_python: Optional[str] = None
    """the python of a venv with jax/flax/optax (driver)"""
    jax_worker: str = str(JAX_WORKER)
    """the JAX timing worker script (driver)"""
    threads: int = 1
    """threads of every worker (1: pinned to the last core; 2: both cores)"""
    rounds: int = 6
    """interleaved rounds (the first dropped)"""
    calls: int = 10
    """calls per worker per piece per round (vae_step); `sample` gets 10x as many"""
    batch_size: int = 256
    """segments per VAE batch (supe.py's --vae-batch-size)"""
    horizon: int = 4
    """H, steps per segment (supe.py's --skill-horizon)"""
    skill_dim: int = 8
    """size of z (supe.py's --skill-dim)"""
    hidden_dim: int = 256
    """width of every VAE layer and of each GRU direction (supe.py's --vae-hidden-dim)"""
    obs_dim: int = 29
    """observation size (AntMaze's)"""
    action_dim: int = 8
    """action size (AntMaze's)"""
    dataset_size: int = 1_000_000
    """synthetic transitions the segments are drawn from"""
    out: str = "docs/benchmarks/vae_vs_jax"
    """output path without extension (.md and .json)"""


def synthetic_data(args):
    """The data both workers draw from (the JAX worker makes the same arrays from the same seed)."""
    rng = np.random.default_rng(0)
    observations = rng.standard_normal((args.dataset_size, args.obs_dim), dtype=np.float32)
    actions = rng.uniform(-1, 1, (args.dataset_size, args.action_dim)).astype(np.float32)
    episode_ends = (np.arange(args.dataset_size) + 1) % EPISODE == 0
    return observations, actions, episode_ends


def torch_worker(args):
    """supe.py's own SkillVAE, optimizer and loss; one call is the body of `pretrain_skills`'s loop, logging aside."""
    import torch

    torch.set_num_threads(args.threads)
    spec = importlib.util.spec_from_file_location("supe", REPO / "supe.py")
    supe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(supe)
    settings = supe.Args(
        skill_dim=args.skill_dim,
        skill_horizon=args.horizon,
        vae_hidden_dim=args.hidden_dim,
        vae_batch_size=args.batch_size,
    )
    data_observations, data_actions, episode_ends = synthetic_data(args)
    starts = torch.as_tensor(supe.segment_starts(episode_ends, settings.skill_horizon))
    torch.manual_seed(0)
    device = torch.device("cpu")
    vae = supe.SkillVAE(
        args.obs_dim,
        args.action_dim,
        settings.vae_hidden_dim,
        settings.skill_dim,
        settings.skill_horizon,
    )
    optimizer = torch.optim.Adam(vae.parameters(), lr=settings.vae_lr)  # as pretrain_skills
    observations = torch.as_tensor(data_observations)
    actions = torch.as_tensor(np.clip(data_actions, -1 + 1e-5, 1 - 1e-5))
    offsets = torch.arange(settings.skill_horizon)

    def sample():
        # [batch, H]
        index = starts[supe.draw_distinct(len(starts), settings.vae_batch_size)][:, None] + offsets
        return observations[index].to(device), actions[index].to(device)

    def vae_step():
        loss, recon_loss, kl_loss = supe.vae_loss(vae, *sample(), settings.kl_coef)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    pieces = dict(vae_step=vae_step, sample=sample)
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


def campaign(args):
    """Both workers started one at a time (each compiles alone), then interleaved rounds."""
    cores = str(os.cpu_count() - 1) if args.threads == 1 else f"0-{args.threads - 1}"
    pin = ["taskset", "-c", cores]
    threads = str(args.threads)
    env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
    xla = (
        "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        if args.threads == 1
        else ""
    )
    sizes = dict(
        OBS_DIM=args.obs_dim,
        ACTION_DIM=args.action_dim,
        HORIZON=args.horizon,
        BATCH=args.batch_size,
    )
    sizes.update(
        SKILL_DIM=args.skill_dim, HIDDEN=args.hidden_dim, DATASET=args.dataset_size, EPISODE=EPISODE
    )
    jax_env = {**env, **{name: str(value) for name, value in sizes.items()}, "XLA_FLAGS": xla}
    own = [
        *pin,
        sys.executable,
        __file__,
        "--role",
        "worker",
        "--threads",
        threads,
        "--batch-size",
        str(args.batch_size),
    ]
    own += [
        "--horizon",
        str(args.horizon),
        "--skill-dim",
        str(args.skill_dim),
        "--hidden-dim",
        str(args.hidden_dim),
    ]
    own += [
        "--obs-dim",
        str(args.obs_dim),
        "--action-dim",
        str(args.action_dim),
        "--dataset-size",
        str(args.dataset_size),
    ]
    workers = []
    for name, command, worker_env in (
        ("JAX", [*pin, args.jax_python, args.jax_worker], jax_env),
        ("torch", own, env),
    ):
        started = time.time()
        workers.append(Worker(name, command, worker_env))
        print(f"the {name} worker is ready after {time.time() - started:.0f} s", flush=True)
    blocks = {(worker.name, piece): [] for worker in workers for piece in PIECES}
    for round_index in range(args.rounds):
        shift = round_index % len(workers)
        for piece in PIECES:
            n = args.calls if piece == "vae_step" else 10 * args.calls
            for worker in workers[shift:] + workers[:shift]:
                blocks[(worker.name, piece)].append(statistics.median(worker.time(piece, n)))
        step_ms = ", ".join(
            f"{w.name} {blocks[(w.name, 'vae_step')][-1] * 1e3:.0f} ms" for w in workers
        )
        print(f"round {round_index + 1}/{args.rounds}: vae_step {step_ms}", flush=True)
    for worker in workers:
        worker.close()
    rows = []
    for piece in PIECES:
        reference = blocks[("JAX", piece)][1:]
        for worker in workers:
            own = blocks[(worker.name, piece)][1:]
            ratios = [mine / theirs for mine, theirs in zip(own, reference)]
            rows.append(dict(piece=piece, worker=worker.name, median_ms=statistics.median(own) * 1e3,
                             ratio=statistics.median(ratios), low=min(ratios), high=max(ratios)))  # fmt: skip
    return rows


def driver(args):
    if not args.jax_python:
        raise SystemExit("error: pass --jax-python (a venv with jax, flax and optax)")
    for path in (args.jax_python, args.jax_worker):
        if not os.path.exists(path):
            raise SystemExit(f"error: {path} does not exist")
    if args.threads not in (1, 2) or args.rounds < 2 or args.calls < 1:
        raise SystemExit("error: --threads must be 1 or 2, --rounds at least 2, --calls at least 1")
    rows = campaign(args)
    versions = subprocess.run([args.jax_python, "-c", "import jax, flax, optax; print(jax.__version__, flax.__version__, "
                               "optax.__version__)"], capture_output=True, text=True).stdout.split()  # fmt: skip
    import torch

    command = "python benchmark/vae_vs_jax.py " + " ".join(
        arg if not arg.startswith("/") else "..." + arg[arg.rfind("/") :] for arg in sys.argv[1:]
    )
    cells = {(row["piece"], row["worker"]): row for row in rows}
    step_hours = {
        name: cells[("vae_step", name)]["median_ms"] * 1e3 / 3600 for name in ("JAX", "torch")
    }
    lines = [
        f"# supe.py's skill-VAE pretraining step against the official `update_vae`'s structure in JAX, {args.threads} "
        "thread(s) each",
        "",
        f"`{command}`",
        "",
        f"torch {torch.__version__}; jax {' / flax '.join(versions[:2])} / optax {versions[2] if len(versions) > 2 else '?'};"
        f" {cpu_description()}, {os.cpu_count()} CPUs; obs {args.obs_dim}, action {args.action_dim}, batch "
        f"{args.batch_size} segments of H={args.horizon}, z {args.skill_dim}, obs MLP and 2 bidirectional GRU layers of "
        f"{args.hidden_dim}, prior and decoder {args.hidden_dim}-{args.hidden_dim}; segments drawn from "
        f"{args.dataset_size:,} synthetic transitions; {args.rounds - 1} timed rounds of {args.calls} steps, the first "
        "dropped. Ratio: torch time over JAX time, the median of the per-round ratios [min-max]; below 1 is faster than "
        f"JAX. 1M pretraining steps: JAX {step_hours['JAX']:.1f} h, torch {step_hours['torch']:.1f} h.",
        "",
        "| piece | JAX ms | torch ms | ratio |",
        "|-|-|-|-|",
    ]
    for piece in PIECES:
        own = cells[(piece, "torch")]
        lines.append(
            f"| {piece} | {cells[(piece, 'JAX')]['median_ms']:.2f} | {own['median_ms']:.2f} | {own['ratio']:.2f} "
            f"[{own['low']:.2f}-{own['high']:.2f}] |"
        )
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
