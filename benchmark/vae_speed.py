"""Time the offline skill phase of supe.py / online_traj_skill.py at the reference configuration: one VAE gradient step
on 256 segments of H=4 (AntMaze: obs 29, action 8; obs-MLP 256-256, 2-layer bidirectional GRU 256, skill 8), and the
projected time of the reference's 1M steps.

    python benchmark/vae_speed.py         # writes docs/benchmarks/vae_speed.md
"""

import importlib.util
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

REPO = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("supe", REPO / "supe.py")
supe = importlib.util.module_from_spec(spec)
spec.loader.exec_module(supe)


@dataclass
class Args:
    rounds: int = 6
    """timed rounds (after 5 warm-up steps)"""
    steps: int = 20
    """VAE steps per round"""
    obs_dim: int = 29
    """observation size (AntMaze)"""
    action_dim: int = 8
    """action size (AntMaze)"""
    hidden_dim: int = 256
    """VAE width"""
    skill_dim: int = 8
    """skill size"""
    horizon: int = 4
    """segment length H"""
    batch_size: int = 256
    """segments per step"""
    out: str = "docs/benchmarks/vae_speed"
    """output path without extension"""


if __name__ == "__main__":
    args = tyro.cli(Args)
    torch.manual_seed(0)
    vae = supe.SkillVAE(args.obs_dim, args.action_dim, args.hidden_dim, args.skill_dim, args.horizon)
    optimizer = torch.optim.Adam(vae.parameters(), lr=3e-4)
    observations = torch.randn(args.batch_size, args.horizon, args.obs_dim)
    actions = torch.rand(args.batch_size, args.horizon, args.action_dim) * 2 - 1

    def step():
        loss, _, _ = supe.vae_loss(vae, observations, actions, 0.1)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    for _ in range(5):
        step()
    per_step = []
    for _ in range(args.rounds):
        start = time.perf_counter()
        for _ in range(args.steps):
            step()
        per_step.append((time.perf_counter() - start) / args.steps)
    median = statistics.median(per_step)
    text = (
        f"# Offline skill phase: VAE gradient step at the reference configuration\n\n"
        f"Command: `python benchmark/vae_speed.py` (batch {args.batch_size} segments of H={args.horizon}, obs {args.obs_dim}, "
        f"action {args.action_dim}, width {args.hidden_dim}, 2-layer BiGRU, skill {args.skill_dim}; {args.rounds} rounds x "
        f"{args.steps} steps; torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs).\n\n"
        f"- median **{median * 1e3:.0f} ms per step** ({1 / median:.1f} steps/s; rounds {min(per_step) * 1e3:.0f}-"
        f"{max(per_step) * 1e3:.0f} ms)\n"
        f"- projected 1,000,000 steps (the reference's `--offline-steps`): **{median * 1e6 / 3600:.1f} h** on this machine\n"
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + ".md").write_text(text)
    print(text)
