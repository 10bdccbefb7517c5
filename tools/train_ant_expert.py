"""Train a directional ant policy on the D4RL ant: the low-level expert behind locally made AntMaze data.

This follows how OGBench made its antmaze datasets (data_gen_scripts/main_sac.py with `online-ant-xy-v0`): SAC on
the D4RL-physics ant (OGBench's online ant: timestep 0.02, gear 30, dt 0.1), rewarded by the displacement of the torso
along a commanded unit direction z in the plane, z resampled every 100 steps and appended to the 27-dim body state
(the ant's own xy is not observed). Episodes last 1000 steps and end early when the torso leaves the healthy height
range [0.2, 1.0]. OGBench's recipe: 400k env steps, one update per step after 10k random steps, 256x256 GELU
networks, lr 1e-4, batch 256, gamma 0.99, tau 0.005, target entropy -0.5 * dim(A), min of two critics.
`--end-when-flipped` also ends an episode when the torso turns upside down. It is off by default: an expert trained
with it (400k steps) ended 34 % of its 1000-step medium-maze episodes on its back at noise 0.2, against 14 % without
(docs/antmaze.md).

The maze data generator (`tools/make_maze_dataset.py`) then steers it: z points from the ant to the next BFS waypoint.
An expert trained on the open floor alone never touches a wall, and flips after wall contacts in the mazes; a second
stage (our addition to OGBench's recipe) fine-tunes it inside a maze on exactly the generator's commands (`--maze`,
`--init-from` the first stage's checkpoint), with the same reward:

    python tools/train_ant_expert.py --out-dir runs/ant_expert               # about 2 h on one core
    python tools/train_ant_expert.py --out-dir runs/ant_expert --resume      # after an interruption
    python tools/train_ant_expert.py --out-dir runs/ant_expert_maze --maze medium --init-from runs/ant_expert/checkpoint.pt \
        --total-timesteps 150000 --learning-starts 5000 --eval-frequency 25000 --checkpoint-frequency 10000  # about 40 min

It runs on one thread (a second thread makes small-batch updates slower on a shared CPU), checkpoints at the first
episode end after every `--checkpoint-frequency` steps (networks, optimiser, replay buffer and every RNG), and a
resumed run continues exactly as the uninterrupted one would. The final actor is written to `<out-dir>/actor.pt`.
"""

import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the run module
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)

CHECKPOINT_KIND = "ant_expert_sac"
CHECKPOINT_VERSION = 3  # 3: tensors and plain values only, read with weights_only=True


@dataclass
class Args:
    out_dir: str = "runs/ant_expert"
    """folder for the TensorBoard logs, checkpoint.pt and the final actor.pt"""
    resume: bool = False
    """continue from <out-dir>/checkpoint.pt (the other flags must match the checkpoint's)"""
    seed: int = 0
    """seed of the networks, the env, the directions and the replay sampling"""
    total_timesteps: int = 400_000
    """env steps (one SAC update per step after --learning-starts)"""
    learning_starts: int = 10_000
    """uniform random actions for this many steps before the first update"""
    hidden_dim: int = 256
    """width of the two hidden layers of actor and critics"""
    learning_rate: float = 1e-4
    """Adam learning rate of actor, critics and temperature"""
    batch_size: int = 256
    """minibatch size of each update"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """Polyak rate of the target critics"""
    target_entropy_scale: float = 0.5
    """the target entropy is -scale * dim(A)"""
    direction_interval: int = 100
    """steps between two commanded directions (ignored with --maze, where the waypoints command)"""
    end_when_flipped: bool = False
    """also end an episode (as a failure) when the torso turns upside down (OGBench ends it on the torso's height only)"""
    maze: Optional[Literal["medium", "large", "ultra"]] = None
    """walk inside this D4RL maze (or TAP's ultra), commanded as the data generator commands (towards the next BFS
    waypoint to a random goal cell) instead of a random direction every --direction-interval steps"""
    init_from: Optional[str] = None
    """start the networks and the temperature from this training's checkpoint.pt (a fine-tune: the replay buffer and the
    optimiser start empty, and the first --learning-starts steps act with the loaded policy, not at random)"""
    episode_length: int = 1000
    """steps per episode (an episode ends earlier if the ant falls)"""
    checkpoint_frequency: int = 20_000
    """checkpoint at the first episode end after every this many steps"""
    eval_frequency: int = 50_000
    """evaluate the deterministic actor every this many steps"""
    eval_episodes: int = 5
    """episodes per evaluation (with and without the dataset's action noise)"""
    eval_action_noise: float = 0.2
    """std of the Gaussian action noise of the noisy evaluation (the maze datasets' level)"""
    log_frequency: int = 5_000
    """steps between two loss logs and progress lines"""


def fail(message):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def check_args(args):
    positive = [
        "total_timesteps",
        "hidden_dim",
        "batch_size",
        "direction_interval",
        "episode_length",
    ]
    positive += ["checkpoint_frequency", "eval_frequency", "log_frequency", "learning_rate"]
    for name in positive:
        if not getattr(args, name) > 0:
            fail(f"--{name.replace('_', '-')} {getattr(args, name)}: must be > 0")
    for name in ["gamma", "tau"]:
        if not 0 < getattr(args, name) <= 1:
            fail(f"--{name} {getattr(args, name)}: must be in (0, 1]")
    if not 0 <= args.learning_starts < args.total_timesteps:
        fail(f"--learning-starts {args.learning_starts}: must be in [0, --total-timesteps)")
    if args.learning_starts < args.batch_size and args.learning_starts > 0:
        fail(
            f"--learning-starts {args.learning_starts}: must be at least --batch-size ({args.batch_size})"
        )
    if args.eval_episodes < 1 or args.eval_action_noise < 0 or args.target_entropy_scale < 0:
        fail("--eval-episodes must be >= 1, --eval-action-noise and --target-entropy-scale >= 0")
    if args.init_from is not None and not args.resume and not os.path.isfile(args.init_from):
        fail(f"--init-from {args.init_from}: no such file (a checkpoint.pt of this script)")


# ---------------------------------------------------------------------------------------------------------------------
# The task: walk along a commanded direction


class DirectionalAnt(gym.Wrapper):
    """Observation = body state (27) ++ unit direction z (2); reward = torso displacement along z per step."""

    def __init__(self, env, interval, seed, end_when_flipped):
        super().__init__(env)
        self.interval = interval
        self.end_when_flipped = end_when_flipped
        self.rng = np.random.default_rng(seed)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, (env.observation_space.shape[0] + 2,), np.float64
        )

    def new_direction(self):
        angle = self.rng.uniform(0, 2 * np.pi)
        self.direction = np.array([np.cos(angle), np.sin(angle)])

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        self.steps = 0
        self.new_direction()
        return np.concatenate([observation, self.direction]), info

    def step(self, action):
        xy_before = self.unwrapped.data.qpos[:2].copy()
        observation, _, terminated, truncated, info = self.env.step(action)
        displacement = self.unwrapped.data.qpos[:2] - xy_before
        reward = float(displacement @ self.direction)
        info["speed_along_direction"] = reward / self.unwrapped.dt
        info["fell"] = terminated  # the torso left the healthy height range
        info["flipped"] = upside_down(self.unwrapped.data)
        terminated = terminated or (self.end_when_flipped and info["flipped"])
        self.steps += 1
        if self.steps % self.interval == 0:
            self.new_direction()
        return np.concatenate([observation, self.direction]), reward, terminated, truncated, info


def upside_down(data):
    """True when the torso's up axis points below the horizon (the z-z entry of its rotation matrix is negative)."""
    return bool(data.xmat[1, 8] < 0)


class MazeDirectionalAnt(gym.Wrapper):
    """The same task inside a D4RL maze, commanded exactly as tools/make_maze_dataset.py steers the expert: z is the unit
    vector to the next BFS waypoint towards a random goal cell, a new goal once the torso is within 0.5 m of it, the start
    a random free cell. The episode ends, as on the open floor, when the torso leaves the healthy height range [0.2, 1]."""

    def __init__(self, env, maze_map, seed, end_when_flipped):
        # the generator's planner, so the commands are the data's
        from make_maze_dataset import WaypointPlanner

        super().__init__(env)
        self.planner = WaypointPlanner(maze_map, scale=4.0, d4rl_frame=True)
        self.free_cells = [
            (i, j) for i, row in enumerate(maze_map) for j, cell in enumerate(row) if cell != 1
        ]
        self.end_when_flipped = end_when_flipped
        self.rng = np.random.default_rng(seed)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (29,), np.float64)

    def random_cell_centre(self):
        return self.planner.centre_of(self.free_cells[self.rng.integers(len(self.free_cells))])

    def command(self):
        xy = self.unwrapped.data.qpos[:2]
        towards = self.planner.waypoint(xy, self.unwrapped.goal) - xy
        self.direction = towards / (np.linalg.norm(towards) + 1e-6)
        return np.concatenate(
            [self.unwrapped.data.qpos[2:], self.unwrapped.data.qvel, self.direction]
        )

    def reset(self, **kwargs):
        _, info = self.env.reset(**kwargs)
        unwrapped = self.unwrapped
        qpos = unwrapped.data.qpos.copy()  # D4RL's reset noise, moved to a random free cell
        qpos[:2] += self.random_cell_centre()
        unwrapped.set_state(qpos, unwrapped.data.qvel.copy())
        unwrapped.goal = (
            self.random_cell_centre() + self.rng.uniform(0, 1, 2) + self.rng.uniform(0, 0.5, 2)
        )
        return self.command(), info

    def step(self, action):
        xy_before = self.unwrapped.data.qpos[:2].copy()
        _, _, _, truncated, info = self.env.step(action)
        if info["success"]:
            self.unwrapped.goal = (
                self.random_cell_centre() + self.rng.uniform(0, 1, 2) + self.rng.uniform(0, 0.5, 2)
            )
        reward = float((self.unwrapped.data.qpos[:2] - xy_before) @ self.direction)
        info["speed_along_direction"] = reward / self.unwrapped.dt
        info["fell"] = not 0.2 <= self.unwrapped.data.qpos[2] <= 1.0
        info["flipped"] = upside_down(self.unwrapped.data)
        terminated = info["fell"] or (self.end_when_flipped and info["flipped"])
        return self.command(), reward, terminated, truncated, info


def diverse_task_name(maze):
    """The task table's diverse task of a maze: medium and large are D4RL's v2 names, ultra TAP's v0."""
    return f"antmaze-{maze}-diverse-{'v0' if maze == 'ultra' else 'v2'}"


def make_ant(episode_length, direction_interval, seed, end_when_flipped=False, maze=None):
    if maze is not None:
        tools = Path(__file__).resolve().parent
        # the data generator's planner and the scripts' D4RL-ant maze
        for folder in (str(tools.parent), str(tools)):
            if folder not in sys.path:
                sys.path.insert(0, folder)
        from tasks import TASKS, D4RLAntMaze

        maze_map = TASKS[diverse_task_name(maze)].maze_map
        layout = [[1 if cell == 1 else 0 for cell in row] for row in maze_map]
        env = gym.wrappers.TimeLimit(D4RLAntMaze(layout, continuing=True), episode_length)
        return MazeDirectionalAnt(env, maze_map, seed, end_when_flipped)
    import ogbench.online_locomotion  # noqa: F401  (registers online-ant-v0, the D4RL-physics ant)

    env = gym.make("online-ant-v0", max_episode_steps=episode_length)
    return DirectionalAnt(env, direction_interval, seed, end_when_flipped)


# ---------------------------------------------------------------------------------------------------------------------
# SAC (OGBench's variant: one optimiser step for critics, actor and temperature, all computed from the same parameters)


def mlp(in_dim, hidden_dim, out_dim=None):
    layers = [
        nn.Linear(in_dim, hidden_dim),
        nn.GELU(),
        nn.Linear(hidden_dim, hidden_dim),
        nn.GELU(),
    ]
    if out_dim is not None:
        layers.append(nn.Linear(hidden_dim, out_dim))
    for layer in layers:
        # variance scaling 1.0, fan_avg, uniform (flax's default_init in OGBench)
        if isinstance(layer, nn.Linear):
            nn.init.xavier_uniform_(layer.weight)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Tanh-squashed Gaussian with a state-dependent std; the heads start small (scale 0.01) as in OGBench."""

    def __init__(self, obs_dim, action_dim, hidden_dim):
        super().__init__()
        self.trunk = mlp(obs_dim, hidden_dim)
        self.mean = nn.Linear(hidden_dim, action_dim)
        self.log_std = nn.Linear(hidden_dim, action_dim)
        for head in (self.mean, self.log_std):
            # variance scaling 0.01 -> gain sqrt(0.01)
            nn.init.xavier_uniform_(head.weight, gain=0.1)
            nn.init.zeros_(head.bias)

    def forward(self, obs):
        hidden = self.trunk(obs)
        return self.mean(hidden), self.log_std(hidden).clamp(-5.0, 2.0)

    def sample(self, obs):
        mean, log_std = self(obs)
        std = log_std.exp()
        pre_tanh = mean + std * torch.randn_like(mean)
        action = torch.tanh(pre_tanh)
        log_prob = (-0.5 * ((pre_tanh - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(
            -1
        )
        # tanh's Jacobian
        log_prob = log_prob - (2 * (np.log(2) - pre_tanh - F.softplus(-2 * pre_tanh))).sum(-1)
        return action, log_prob

    @torch.no_grad()
    def act(self, obs):
        """The deterministic action (the mode, tanh of the mean), as OGBench's generators use it."""
        return torch.tanh(self(torch.as_tensor(obs, dtype=torch.float32))[0]).numpy()


class TwinCritic(nn.Module):
    def __init__(self, obs_dim, action_dim, hidden_dim):
        super().__init__()
        self.q1 = mlp(obs_dim + action_dim, hidden_dim, 1)
        self.q2 = mlp(obs_dim + action_dim, hidden_dim, 1)

    def forward(self, obs, action):
        obs_action = torch.cat([obs, action], -1)
        return torch.stack([self.q1(obs_action).squeeze(-1), self.q2(obs_action).squeeze(-1)])


class SAC(nn.Module):
    def __init__(self, obs_dim, action_dim, args):
        super().__init__()
        self.actor = Actor(obs_dim, action_dim, args.hidden_dim)
        self.critic = TwinCritic(obs_dim, action_dim, args.hidden_dim)
        self.target_critic = TwinCritic(obs_dim, action_dim, args.hidden_dim)
        self.target_critic.load_state_dict(self.critic.state_dict())
        self.target_critic.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.zeros(()))  # alpha starts at 1
        self.target_entropy = -args.target_entropy_scale * action_dim
        self.gamma, self.tau = args.gamma, args.tau
        trained = [*self.actor.parameters(), *self.critic.parameters(), self.log_alpha]
        self.optimizer = torch.optim.Adam(trained, lr=args.learning_rate)

    def update(self, obs, action, reward, mask, next_obs):
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(next_obs)
            next_q = self.target_critic(next_obs, next_action).min(0).values
            target_q = reward + self.gamma * mask * (next_q - alpha * next_log_prob)
        critic_loss = ((self.critic(obs, action) - target_q) ** 2).mean(1).sum()

        new_action, log_prob = self.actor.sample(obs)
        self.critic.requires_grad_(False)  # the actor's loss moves the actor only
        actor_loss = (alpha * log_prob - self.critic(obs, new_action).min(0).values).mean()
        self.critic.requires_grad_(True)
        entropy = -log_prob.detach().mean()
        alpha_loss = self.log_alpha.exp() * (entropy - self.target_entropy)

        self.optimizer.zero_grad(set_to_none=True)
        (critic_loss + actor_loss + alpha_loss).backward()
        self.optimizer.step()
        with torch.no_grad():
            for target, online in zip(self.target_critic.parameters(), self.critic.parameters()):
                target.lerp_(online, self.tau)
        return critic_loss.detach(), actor_loss.detach(), alpha, entropy


class ReplayBuffer:
    def __init__(self, capacity, obs_dim, action_dim, seed):
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, action_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.masks = np.zeros(capacity, np.float32)
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def add(self, obs, action, reward, mask, next_obs):
        i = self.size
        self.obs[i], self.actions[i], self.rewards[i], self.masks[i], self.next_obs[i] = (
            obs,
            action,
            reward,
            mask,
            next_obs,
        )
        self.size += 1

    def sample(self, batch_size):
        index = self.rng.integers(0, self.size, batch_size)
        fields = (self.obs, self.actions, self.rewards, self.masks, self.next_obs)
        return [torch.from_numpy(field[index]) for field in fields]


# ---------------------------------------------------------------------------------------------------------------------
# Evaluation, checkpoints


def evaluate(actor, args, action_noise, seed):
    """Mean speed along the commanded direction (m/s) and the fractions of episodes that fell or flipped.

    Evaluation episodes always run to their end or a fall, so a flip is counted, never hidden by an early end."""
    env = make_ant(
        args.episode_length, args.direction_interval, seed, end_when_flipped=False, maze=args.maze
    )
    noise_rng = np.random.default_rng(seed)
    speeds, fallen, flipped = [], 0, 0
    for episode in range(args.eval_episodes):
        obs, _ = env.reset(seed=seed + episode)
        ever_flipped, fell, done = False, False, False
        while not done:
            action = actor.act(obs) + noise_rng.normal(0, action_noise, env.action_space.shape) * (
                action_noise > 0
            )
            obs, _, terminated, truncated, info = env.step(np.clip(action, -1, 1))
            speeds.append(info["speed_along_direction"])
            ever_flipped |= info["flipped"]
            fell = info["fell"]
            done = terminated or truncated
        fallen += fell
        flipped += ever_flipped
    return float(np.mean(speeds)), fallen / args.eval_episodes, flipped / args.eval_episodes


def atomic_save(obj, path):
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_checkpoint(path, args, step, agent, buffer, env, episode):
    atomic_save(
        {
            "kind": CHECKPOINT_KIND,
            "version": CHECKPOINT_VERSION,
            "args": asdict(args),
            "step": step,
            "episode": episode,
            "agent": agent.state_dict(),
            "optimizer": agent.optimizer.state_dict(),
            "buffer": {
                # the filled part only
                name: torch.from_numpy(getattr(buffer, name)[: buffer.size].copy())
                for name in ("obs", "next_obs", "actions", "rewards", "masks")
            },
            "rng": {
                "torch": torch.get_rng_state(),
                "buffer": buffer.rng.bit_generator.state,
                "env": env.unwrapped.np_random.bit_generator.state,
                "direction": env.rng.bit_generator.state,
                "action_space": env.action_space.np_random.bit_generator.state,
            },
        },
        path,
    )


def load_checkpoint(path, args):
    if not path.exists():
        fail(f"--resume: no checkpoint at {path} (start without --resume)")
    try:
        state = torch.load(path, weights_only=True)
    except Exception as error:
        fail(f"--resume: {path} is not a readable checkpoint ({type(error).__name__})")
    if not isinstance(state, dict) or state.get("kind") != CHECKPOINT_KIND:
        fail(f"--resume: {path} was not written by tools/train_ant_expert.py")
    if state["version"] != CHECKPOINT_VERSION:
        fail(
            f"--resume: {path} has checkpoint version {state['version']}, this script writes {CHECKPOINT_VERSION}"
        )
    for name, value in asdict(args).items():
        if name not in ("resume", "out_dir") and state["args"].get(name) != value:
            fail(
                f"--resume: {path} was made with --{name.replace('_', '-')} {state['args'].get(name)}, not {value}"
            )
    return state


def load_trained_agent(path, args):
    """The agent's weights of another training's checkpoint, refused unless its networks have this run's shapes."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        fail(f"--init-from {path} is not a readable checkpoint ({type(error).__name__})")
    if not isinstance(state, dict) or state.get("kind") != CHECKPOINT_KIND:
        fail(
            f"--init-from {path} was not written by tools/train_ant_expert.py (pass its checkpoint.pt, not actor.pt)"
        )
    if state["args"]["hidden_dim"] != args.hidden_dim:
        fail(
            f"--init-from {path} has --hidden-dim {state['args']['hidden_dim']}, not {args.hidden_dim}"
        )
    return state["agent"]


def save_actor(path, actor, args, obs_dim, action_dim, step):
    atomic_save(
        {
            "kind": "ant_expert_actor",
            "obs_dim": obs_dim,
            "action_dim": action_dim,
            "hidden_dim": args.hidden_dim,
            "env": "ogbench online-ant-v0 (D4RL ant) + a unit direction"
            + (f", in the {args.maze} maze" if args.maze else ""),
            "steps": step,
            "actor": actor.state_dict(),
        },
        path,
    )


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_args(args)
    check_writable(args.out_dir, "--out-dir")
    out_dir = Path(args.out_dir)
    checkpoint_path = out_dir / "checkpoint.pt"
    if not args.resume and checkpoint_path.exists():
        fail(f"{checkpoint_path} exists: pass --resume to continue that run, or another --out-dir")
    state = load_checkpoint(checkpoint_path, args) if args.resume else None
    initial_agent = (
        load_trained_agent(args.init_from, args)
        if args.init_from is not None and state is None
        else None
    )
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        fail(f"--out-dir {out_dir}: cannot create it ({error.strerror})")

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    env = make_ant(
        args.episode_length,
        args.direction_interval,
        args.seed + 1,
        args.end_when_flipped,
        args.maze,
    )
    env.action_space.seed(args.seed + 2)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = SAC(obs_dim, action_dim, args)
    buffer = ReplayBuffer(args.total_timesteps, obs_dim, action_dim, args.seed + 3)
    start_step, episode = 0, 0
    if state is None:
        if initial_agent is not None:
            try:
                agent.load_state_dict(initial_agent)
            except RuntimeError as error:
                fail(
                    f"--init-from {args.init_from} holds other networks: {str(error).splitlines()[0]}"
                )
            print(f"fine-tuning the networks of {args.init_from}")
        obs, _ = env.reset(seed=args.seed)
    else:  # checkpoints are taken at episode ends, so the resumed run starts the same next episode
        agent.load_state_dict(state["agent"])
        agent.optimizer.load_state_dict(state["optimizer"])
        for name, stored in state["buffer"].items():
            getattr(buffer, name)[: len(stored)] = stored
        buffer.size = len(state["buffer"]["rewards"])
        torch.set_rng_state(state["rng"]["torch"])
        buffer.rng.bit_generator.state = state["rng"]["buffer"]
        env.reset(seed=args.seed)  # builds the env's generator; its state is then overwritten
        env.unwrapped.np_random.bit_generator.state = state["rng"]["env"]
        env.rng.bit_generator.state = state["rng"]["direction"]
        env.action_space.np_random.bit_generator.state = state["rng"]["action_space"]
        obs, _ = env.reset()
        start_step, episode = state["step"], state["episode"]
        print(f"resumed from {checkpoint_path} at step {start_step}")
    writer = SummaryWriter(str(out_dir), purge_step=start_step + 1 if start_step else None)
    if not start_step:
        writer.add_text(
            "hyperparameters",
            "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in asdict(args).items()),
        )

    episode_return, episode_length = 0.0, 0
    next_checkpoint = (start_step // args.checkpoint_frequency + 1) * args.checkpoint_frequency
    start_time, losses = time.time(), None
    for step in range(start_step + 1, args.total_timesteps + 1):
        if step <= args.learning_starts and args.init_from is None:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                action = agent.actor.sample(torch.as_tensor(obs, dtype=torch.float32))[0].numpy()
        next_obs, reward, terminated, truncated, info = env.step(action)
        buffer.add(obs, action, reward, float(not terminated), next_obs)
        obs = next_obs
        episode_return += reward
        episode_length += 1

        if step > args.learning_starts:
            losses = agent.update(*buffer.sample(args.batch_size))
        if step % args.log_frequency == 0:
            sps = int((step - start_step) / (time.time() - start_time))
            writer.add_scalar("charts/SPS", sps, step)
            if losses is not None:
                for name, value in zip(("qf_loss", "actor_loss", "alpha", "entropy"), losses):
                    writer.add_scalar(f"losses/{name}", float(value), step)
            print(f"step {step}/{args.total_timesteps}  SPS {sps}", flush=True)
        if step % args.eval_frequency == 0 or step == args.total_timesteps:
            speed, fallen, flipped = evaluate(agent.actor, args, 0.0, seed=10_000)
            noisy_speed, noisy_fallen, noisy_flipped = evaluate(
                agent.actor, args, args.eval_action_noise, seed=20_000
            )
            for name, value in [("speed", speed), ("fallen", fallen), ("flipped", flipped)]:
                writer.add_scalar(f"eval/{name}", value, step)
            for name, value in [
                ("speed", noisy_speed),
                ("fallen", noisy_fallen),
                ("flipped", noisy_flipped),
            ]:
                writer.add_scalar(f"eval_noisy/{name}", value, step)
            print(
                f"eval at {step}: {speed:.2f} m/s along z, fallen {fallen:.0%}, flipped {flipped:.0%}; with noise "
                f"{args.eval_action_noise}: {noisy_speed:.2f} m/s, fallen {noisy_fallen:.0%}, flipped {noisy_flipped:.0%}",
                flush=True,
            )

        if terminated or truncated:
            writer.add_scalar("charts/episodic_return", episode_return, step)
            writer.add_scalar("charts/episodic_length", episode_length, step)
            writer.add_scalar("charts/fallen", float(info["fell"]), step)
            writer.add_scalar("charts/flipped", float(info["flipped"]), step)
            episode += 1
            episode_return, episode_length = 0.0, 0
            if step >= next_checkpoint and step < args.total_timesteps:
                save_checkpoint(checkpoint_path, args, step, agent, buffer, env, episode)
                next_checkpoint = (
                    step // args.checkpoint_frequency + 1
                ) * args.checkpoint_frequency
            obs, _ = env.reset()

    save_actor(out_dir / "actor.pt", agent.actor, args, obs_dim, action_dim, args.total_timesteps)
    writer.close()
    print(f"wrote {out_dir / 'actor.pt'}")
