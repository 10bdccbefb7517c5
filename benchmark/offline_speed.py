"""Time the offline phases at the reference configurations (AntMaze: obs 29, action 8), and project the reference's
1M pretraining steps: one VAE step of supe.py / online_traj_skill.py (256 segments of H=4, obs-MLP 256-256, 2-layer
bidirectional GRU 256, skill 8) and one HILP step of hilp_offline.py (1024 transitions, 512x3 networks, skill 32).

    python benchmark/offline_speed.py         # writes docs/benchmarks/offline_speed.md
"""

import importlib.util
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task module the scripts import
from experiment import check_writable, cpu_description  # noqa: E402


def load(name):
    spec = importlib.util.spec_from_file_location(name, REPO / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


supe, hilp_offline = load("supe"), load("hilp_offline")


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
    hilp_batch_size: int = 1024
    """HILP transitions per step"""
    hilp_hidden_dim: int = 512
    """HILP width"""
    hilp_skill_dim: int = 32
    """HILP skill size"""
    out: str = "docs/benchmarks/offline_speed"
    """output path without extension"""


class HILPSettings:
    hilp_gamma, value_expectile, skill_expectile, awr_temperature = 0.99, 0.95, 0.9, 10.0


def median_step_time(step, rounds, steps):
    for _ in range(3):
        step()
    per_step = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(steps):
            step()
        per_step.append((time.perf_counter() - start) / steps)
    return statistics.median(per_step), min(per_step), max(per_step)


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_writable(args.out)
    torch.manual_seed(0)
    vae = supe.SkillVAE(
        args.obs_dim, args.action_dim, args.hidden_dim, args.skill_dim, args.horizon
    )
    vae_optimizer = torch.optim.Adam(vae.parameters(), lr=3e-4)
    observations = torch.randn(args.batch_size, args.horizon, args.obs_dim)
    actions = torch.rand(args.batch_size, args.horizon, args.action_dim) * 2 - 1

    def vae_step():
        loss, _, _ = supe.vae_loss(vae, observations, actions, 0.1)
        vae_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        vae_optimizer.step()

    hilp = hilp_offline.HILP(
        args.obs_dim, args.action_dim, args.hilp_hidden_dim, args.hilp_skill_dim
    )
    hilp_optimizer = torch.optim.Adam([p for p in hilp.parameters() if p.requires_grad], lr=3e-4)
    rows = args.hilp_batch_size
    batch = hilp_offline.Batch(torch.randn(rows, args.obs_dim), torch.rand(rows, args.action_dim) * 2 - 1, torch.zeros(rows),
                               torch.ones(rows), torch.randn(rows, args.obs_dim))  # fmt: skip
    goals, success = torch.randn(rows, args.obs_dim), (torch.rand(rows) < 0.01).float()

    def hilp_step():
        skills = hilp_offline.random_skills(rows, args.hilp_skill_dim, "cpu")
        loss, _ = hilp_offline.hilp_losses(hilp, batch, goals, success, skills, HILPSettings)
        hilp_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        with torch.no_grad():
            for target, online in [
                (hilp.phi_target, hilp.phi),
                (hilp.skill_critics_target, hilp.skill_critics),
            ]:
                torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), 0.005)
        hilp_optimizer.step()

    lines = [f"# Offline phases at the reference configurations\n\nCommand: `python benchmark/offline_speed.py` "
             f"({args.rounds} rounds x {args.steps} steps after 3 warm-up steps; torch {torch.__version__}, "
             f"{torch.get_num_threads()} threads, {os.cpu_count()} CPUs;\n{cpu_description()}).\n",
             "| phase | configuration | median ms per step "
             "[min-max over rounds] | steps/s | projected 1M steps |", "|-|-|-|-|-|"]  # fmt: skip
    for name, config, step in [
        ("VAE skills (supe.py, online_traj_skill.py)", f"batch {args.batch_size} segments of H={args.horizon}, width "
         f"{args.hidden_dim}, 2-layer BiGRU, skill {args.skill_dim}", vae_step),
        ("HILP (hilp_offline.py)", f"batch {rows}, width {args.hilp_hidden_dim}, skill {args.hilp_skill_dim}", hilp_step),
    ]:  # fmt: skip
        median, low, high = median_step_time(step, args.rounds, args.steps)
        lines.append(f"| {name} | {config} | {median * 1e3:.0f} [{low * 1e3:.0f}-{high * 1e3:.0f}] | {1 / median:.1f} | "
                     f"{median * 1e6 / 3600:.1f} h |")  # fmt: skip
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + ".md").write_text(text)
    print(text)
