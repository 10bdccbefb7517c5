"""Time one paper-config RLPD update call (obs 29, action 8, batch 256, UTD 20, 10 LayerNorm critics of 3x256):
the batched ensemble of explore_baseline.py (eager, and with --compile) against a plain Python loop over 10 critic
modules, interleaved in one process (A B C A B C ..., the order rotated every round) so all variants see the same
background load. Also times the per-call extras (RND bonuses, offline labels, reward-model update).

    python benchmark/update_speed.py                      # writes docs/benchmarks/update_speed.{md,json}
    python benchmark/update_speed.py --rounds 2 --no-compile   # a quick look
"""

import copy
import importlib.util
import json
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import torch
import torch.nn as nn
import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task module the scripts import
from experiment import check_writable, cpu_description  # noqa: E402

spec = importlib.util.spec_from_file_location("explore_baseline", REPO / "explore_baseline.py")
explore = importlib.util.module_from_spec(spec)
spec.loader.exec_module(explore)


@dataclass
class Args:
    rounds: int = 7
    """interleaved rounds (the first is dropped as warm-up)"""
    calls: int = 3
    """update calls per variant per round"""
    compile: bool = True
    """include the torch.compile variant (about a minute of compilation first)"""
    obs_dim: int = 29
    """observation size (AntMaze)"""
    action_dim: int = 8
    """action size (AntMaze)"""
    hidden_dim: int = 256
    """width of every MLP layer"""
    num_qs: int = 10
    """critics in the ensemble"""
    batch_size: int = 256
    """critic minibatch"""
    utd_ratio: int = 20
    """critic minibatches per update call"""
    out: str = "docs/benchmarks/update_speed"
    """output path without extension"""


class Settings:
    """The update's hyperparameters (AntMaze: one random target critic, no entropy backup)."""

    def __init__(self, args):
        self.batch_size, self.utd_ratio, self.num_qs, self.num_min_qs = (
            args.batch_size,
            args.utd_ratio,
            args.num_qs,
            1,
        )
        self.gamma, self.tau, self.backup_entropy, self.target_entropy = (
            0.99,
            0.005,
            False,
            -args.action_dim / 2,
        )
        self.policy_lr = self.q_lr = self.alpha_lr = 3e-4


class LoopCritic(nn.Module):
    """The naive ensemble: a Python list of independent nn.Sequential critics."""

    def __init__(self, batched):
        super().__init__()
        net, members = batched.net, []
        for e in range(net.out.weight.shape[0]):
            layers = []
            for i, linear in enumerate(net.hidden):
                dense = nn.Linear(*linear.weight.shape[1:])
                norm = nn.LayerNorm(linear.weight.shape[2], eps=1e-6)
                with torch.no_grad():
                    dense.weight.copy_(linear.weight[e].T), dense.bias.copy_(linear.bias[e, 0])
                    (
                        norm.weight.copy_(net.norm_scales[i][e, 0]),
                        norm.bias.copy_(net.norm_biases[i][e, 0]),
                    )
                layers += [dense, norm, nn.ReLU()]
            head = nn.Linear(*net.out.weight.shape[1:])
            with torch.no_grad():
                head.weight.copy_(net.out.weight[e].T), head.bias.copy_(net.out.bias[e, 0])
            members.append(nn.Sequential(*layers, head))
        self.members = nn.ModuleList(members)

    def forward(self, obs, actions, members=None):
        x = torch.cat([obs, actions], -1)
        chosen = self.members if members is None else [self.members[i] for i in members.tolist()]
        return torch.stack([member(x).squeeze(-1) for member in chosen])


def loop_agent_from(agent, fused=False):
    """A copy of `agent` whose critic and target are loops of modules with the same weights; default (for-loop) Adam."""
    loop = copy.deepcopy(agent)
    loop.critic, loop.critic_target = LoopCritic(agent.critic), LoopCritic(agent.critic_target)
    loop.critic_target.requires_grad_(False)
    optimizers = {
        "actor": torch.optim.Adam(loop.actor.parameters(), lr=3e-4, fused=fused),
        "critic": torch.optim.Adam(loop.critic.parameters(), lr=3e-4, fused=fused),
        "alpha": torch.optim.Adam([loop.log_alpha], lr=3e-4),
    }
    return loop, optimizers


def random_batch(rows, obs_dim, action_dim):
    return explore.Batch(
        torch.randn(rows, obs_dim),
        torch.rand(rows, action_dim) * 2 - 1,
        -torch.ones(rows),
        torch.ones(rows),
        torch.randn(rows, obs_dim),
    )


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_writable(args.out)
    settings = Settings(args)
    torch.manual_seed(0)
    rows = args.batch_size * args.utd_ratio
    batches = [random_batch(rows, args.obs_dim, args.action_dim) for _ in range(4)]

    agent = explore.RLPDAgent(args.obs_dim, args.action_dim, args.hidden_dim, args.num_qs, 0.05)
    variants = {
        "batched (eager)": (
            agent,
            agent.make_optimizers(settings),
            explore.compile_loss_fns("no", 0),
        )
    }
    loop, loop_optimizers = loop_agent_from(agent)
    variants["loop of 10 modules (eager, default Adam)"] = (
        loop,
        loop_optimizers,
        explore.compile_loss_fns("no", 0),
    )
    if args.compile:
        compiled = copy.deepcopy(agent)
        variants["batched + --compile"] = (
            compiled,
            compiled.make_optimizers(settings),
            explore.compile_loss_fns("yes", 0),
        )

    reward_model = explore.RewardModel(args.obs_dim, args.action_dim, args.hidden_dim)
    rm_optimizer = torch.optim.Adam(reward_model.parameters(), lr=3e-4, fused=True)
    rnd = explore.RND(args.obs_dim, args.action_dim, args.hidden_dim, 2.0)
    half = rows // 2

    # the rest of one ExPLORe update step: bonuses, offline labels, reward-model update
    def extras(batch):
        offline, online = (
            explore.Batch(*(x[:half] for x in batch)),
            explore.Batch(*(x[half:] for x in batch)),
        )
        labels = SimpleNamespace(offline_relabel_type="min", rnd_offline=True)
        explore.label_offline_batch(offline, labels, -1.0, reward_model, rnd)
        rnd.bonus(online.observations, online.actions)
        explore.update_reward_model(reward_model, rm_optimizer, online, args.utd_ratio)

    def reward_model_update(batch):
        explore.update_reward_model(
            reward_model, rm_optimizer, explore.Batch(*(x[half:] for x in batch)), args.utd_ratio
        )

    timed = {
        name: (lambda b, v=v: explore.rlpd_update(v[0], v[1], b, settings, v[2]))
        for name, v in variants.items()
    }
    timed["extras: RND bonus x2 + offline labels + RM update"] = extras
    timed["RM update alone (20 slices of 128)"] = reward_model_update

    start = time.time()
    for name, fn in timed.items():  # warm-up (and compilation)
        for i in range(3):
            fn(batches[i % len(batches)])
        print(f"warm-up {name}: done at {time.time() - start:.0f} s", flush=True)

    times = {name: [] for name in timed}
    names = list(timed)
    for round_index in range(args.rounds):
        order = names[round_index % len(names) :] + names[: round_index % len(names)]
        for name in order:
            block = []
            for call in range(args.calls):
                t0 = time.perf_counter()
                timed[name](batches[call % len(batches)])
                block.append(time.perf_counter() - t0)
            if round_index > 0:
                times[name].append(statistics.median(block))
        print(
            f"round {round_index + 1}/{args.rounds}: "
            + ", ".join(f"{n[:20]} {times[n][-1] * 1e3:.0f} ms" for n in names if times[n]),
            flush=True,
        )

    loop_name, batched_name = names[1], names[0]
    result = {
        "config": vars(args),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cpu": cpu_description(),
        "command": "python benchmark/update_speed.py",
        "median_ms": {},
        "speedup_vs_loop": {},
    }
    lines = [
        f"# Update-call speed ({args.utd_ratio} critic minibatches of {args.batch_size}, {args.num_qs} critics of "
        f"3x{args.hidden_dim}, obs {args.obs_dim}, action {args.action_dim})",
        "",
        f"Command: `python benchmark/update_speed.py` ({args.rounds - 1} timed rounds x {args.calls} calls, interleaved; "
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs; {cpu_description()}).",
        "",
        "| variant | median ms per call | [min-max over rounds] | speed-up vs loop (median of per-round ratios) |",
        "|-|-|-|-|",
    ]
    for name in names:
        result["median_ms"][name] = statistics.median(times[name]) * 1e3
        ratios = [loop_time / own for loop_time, own in zip(times[loop_name], times[name])]
        result["speedup_vs_loop"][name] = statistics.median(ratios)
        speedup = (
            f"{statistics.median(ratios):.2f}x [{min(ratios):.2f}-{max(ratios):.2f}]"
            if not name.startswith(("extras", "RM"))
            else "-"
        )
        lines.append(
            f"| {name} | {result['median_ms'][name]:.0f} | "
            f"[{min(times[name]) * 1e3:.0f}-{max(times[name]) * 1e3:.0f}] | {speedup} |"
        )
    rm_share = statistics.median(rm / own for rm, own in zip(times[names[-1]], times[batched_name]))
    result["rm_update_share_of_update_call"] = rm_share
    lines += [
        "",
        f"Reward-model update / batched eager update call (median of per-round ratios): {rm_share:.1%}.",
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + ".md").write_text("\n".join(lines) + "\n")
    Path(args.out + ".json").write_text(json.dumps(result, indent=2) + "\n")
    print("\n".join(lines))
