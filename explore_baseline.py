"""ExPLORe: RLPD on raw actions, with the unlabeled offline data relabelled optimistically (reward model + RND).

Paper: "Leveraging Skills from Unlabeled Prior Data for Efficient Online Exploration" (SUPE, arXiv 2410.18076),
baseline "ExPLORe" (Li et al., arXiv 2311.05067), as re-implemented in the official SUPE code
(aarontrinh02/MoSAUD @ 290ab07, train_finetuning_explore.py).
Docs: docs/explore_baseline.md
Usage: python explore_baseline.py --env antmaze-large-diverse-v2
"""

import os
import random
import time
from dataclasses import dataclass
from typing import Literal, NamedTuple, Optional

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from typing_extensions import Annotated

import experiment
import tasks


@dataclass
class Args:
    # [shared:args-common] begin
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    seed: int = 1
    """seed of the experiment"""
    torch_deterministic: bool = True
    """if True, sets `torch.backends.cudnn.deterministic=True` (CPU runs are reproducible anyway)"""
    cuda: bool = True
    """use CUDA when available (falls back to CPU)"""
    track: bool = False
    """track the run with Weights and Biases (needs `pip install wandb`)"""
    wandb_project_name: str = "supe"
    """the wandb project name (one project for all four scripts, so runs overlay)"""
    wandb_entity: Optional[str] = None
    """the entity (team) of wandb's project"""
    capture_video: bool = False
    """film the first evaluation episode of each round into `videos/{run_name}` (needs moviepy)"""
    save_model: bool = False
    """save model weights to `runs/{run_name}/{exp_name}.pt` at the end"""
    env_id: Annotated[str, tyro.conf.arg(aliases=("--env",))] = "antmaze-large-diverse-v2"
    """the task: D4RL-style (antmaze-large-diverse-v2, goal variant ...-v2-3) or an OGBench id"""
    dataset_id: Optional[str] = None
    """a Minari dataset id instead of the task's default (e.g. one that tools/ made)"""
    dataset_path: Optional[str] = None
    """the offline data from a local Minari dataset folder, a D4RL .hdf5 or an OGBench .npz"""
    eval_frequency: int = 10_000
    """evaluate every N environment steps (and at step 0 and at the end)"""
    eval_episodes: int = 10
    """episodes per evaluation (deterministic high level; the skill scripts sample the low level)"""
    checkpoint_frequency: int = 10_000
    """save a resumable `runs/{run_name}/checkpoint.pt` every N env steps (at an episode start),
    and every N pretraining steps in the skill scripts; 0 turns it off"""
    resume: Optional[str] = None
    """resume a run from this checkpoint.pt (pass the same flags as the original run)"""
    compile: Literal["auto", "yes", "no"] = "auto"
    """torch.compile the losses (about 1 min to compile on CPU the first time, then about 20 %
    less time per update on one thread); auto: when the run makes at least 10,000 update calls"""
    matmul_precision: Literal["tf32", "float32", "bf16"] = "tf32"
    """float32 matrix products (linear layers, the critics' bmm, GPU GRUs): tf32 = TF32 on NVIDIA
    Ampere+ GPUs and float32 on CPU, as JAX (the official code) computes; float32 everywhere;
    bf16 = bfloat16 products summed in float32 on CPUs with bf16 (else float32), TF32 on GPUs"""
    ant: Optional[Literal["gymnasium", "d4rl"]] = None
    """antmaze: gymnasium-robotics' ant (Minari's) or D4RL's (the paper's); default: the data's"""
    # [shared:args-common] end

    # Algorithm specific arguments
    total_timesteps: int = 300_000
    """total environment steps of online training"""
    learning_starts: int = 5_000
    """env steps of uniform random actions before the first update"""
    buffer_size: Optional[int] = None
    """capacity of the online replay buffer (default: total_timesteps, so nothing is evicted)"""
    batch_size: int = 256
    """the critic minibatch size"""
    utd_ratio: int = 20
    """critic minibatches per update call (update-to-data ratio); the actor and temperature step once per call"""
    offline_ratio: float = 0.5
    """fraction of every minibatch drawn from the offline data (0 = no offline data: the "Online" baseline)"""
    gamma: float = 0.99
    """the discount factor gamma"""
    tau: float = 0.005
    """target network Polyak rate"""
    policy_lr: float = 3e-4
    """the learning rate of the actor"""
    q_lr: float = 3e-4
    """the learning rate of the critic ensemble"""
    alpha_lr: float = 3e-4
    """the learning rate of the entropy temperature"""
    hidden_dim: int = 256
    """width of every MLP layer (actor, critics, RND, reward model)"""
    num_qs: int = 10
    """number of critics in the ensemble"""
    num_min_qs: Optional[int] = None
    """random target critics the TD target takes the min over (default: 1 mazes, 2 manipulation)"""
    init_temperature: Optional[float] = None
    """initial entropy temperature alpha (default: 0.05 mazes, 1.0 kitchen, cube and scene)"""
    target_entropy: Optional[float] = None
    """the entropy target (default: -action_dim / 2)"""
    backup_entropy: bool = False
    """subtract the entropy term in the TD target (off in every SUPE/ExPLORe run)"""
    offline_relabel_type: Optional[Literal["min", "pred", "gt"]] = None
    """offline reward label: `min` dataset minimum (mazes), `pred` reward model (else), `gt` dataset"""
    rnd_coef: float = 2.0
    """RND bonus coefficient (ExPLORe: 2, a quarter of the skill methods' 8)"""
    rnd_offline: bool = True
    """add the RND bonus to offline rewards (`--no-rnd-offline` for the Online baseline)"""
    rnd_online: bool = True
    """add the RND bonus to online rewards"""
    rnd_learning_starts: int = 10_000
    """env step from which the RND predictor trains (on the newest transition)"""
    rm_learning_starts: Optional[int] = None
    """env step from which the reward model trains (default: 10000 mazes, 5000 manipulation)"""


# the values each numeric flag may take, checked before anything is created (experiment.py adds the
# flags every script has)
FLAG_RANGES = {
    "[1, inf)": "buffer_size batch_size utd_ratio hidden_dim num_qs num_min_qs",
    "[0, inf)": "total_timesteps learning_starts rnd_coef rnd_learning_starts rm_learning_starts",
    "(0, inf)": "policy_lr q_lr alpha_lr init_temperature",
    "(0, 1)": "gamma",
    "(0, 1]": "tau",
    "[0, 1]": "offline_ratio",
    "(-inf, inf)": "target_entropy",
}


# ALGO LOGIC: networks
# [shared:networks] begin
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def flax_init_(weight, bias=None):
    """Flax's Dense default: Xavier-uniform kernel, zero bias (PyTorch's default init differs)."""
    fan_in, fan_out = weight.shape[-2], weight.shape[-1]
    bound = (6.0 / (fan_in + fan_out)) ** 0.5
    nn.init.uniform_(weight, -bound, bound)
    if bias is not None:
        nn.init.zeros_(bias)


def mlp(in_dim, hidden_dim, num_layers, out_dim):
    """Linear-ReLU x num_layers, then a linear head; Flax initialisation."""
    layers, dim = [], in_dim
    for _ in range(num_layers):
        layers += [nn.Linear(dim, hidden_dim), nn.ReLU()]
        dim = hidden_dim
    layers.append(nn.Linear(dim, out_dim))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            # torch stores [out, in]; the transpose is a view
            flax_init_(layer.weight.T, layer.bias)
    return nn.Sequential(*layers)


class EnsembleLinear(nn.Module):
    """E independent linear layers as one batched matmul: y[e] = x[e] @ W[e] + b[e]."""

    def __init__(self, num_members, in_dim, out_dim):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_members, in_dim, out_dim))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, out_dim))
        flax_init_(self.weight)

    def forward(self, x, members=None):
        weight, bias = self.weight, self.bias
        if members is not None:  # only the chosen members compute
            weight, bias = weight[members], bias[members]
        if x.dim() == 2:  # the same input for every member
            x = x.expand(weight.shape[0], *x.shape)
        # compiled, the bias add fuses into the next kernel (baddbmm copies it first)
        return torch.bmm(x, weight) + bias


class EnsembleMLP(nn.Module):
    """E independent MLPs (Dense -> [LayerNorm] -> ReLU per hidden layer, then Dense) run together.

    `members` selects a subset (e.g. the random target critics), so unused members cost nothing."""

    def __init__(self, num_members, in_dim, hidden_dim, num_layers, out_dim, layer_norm):
        super().__init__()
        dims = [in_dim] + [hidden_dim] * num_layers
        self.hidden = nn.ModuleList(
            EnsembleLinear(num_members, a, b) for a, b in zip(dims[:-1], dims[1:])
        )
        self.norm_scales = nn.ParameterList(
            nn.Parameter(torch.ones(num_members, 1, hidden_dim))
            for _ in range(num_layers * layer_norm)
        )
        self.norm_biases = nn.ParameterList(
            nn.Parameter(torch.zeros(num_members, 1, hidden_dim))
            for _ in range(num_layers * layer_norm)
        )
        self.out = EnsembleLinear(num_members, hidden_dim, out_dim)

    def forward(self, x, members=None):
        for i, linear in enumerate(self.hidden):
            x = linear(x, members)
            if len(self.norm_scales):  # flax LayerNorm: eps 1e-6, per-member affine
                scale, bias = self.norm_scales[i], self.norm_biases[i]
                if members is not None:
                    scale, bias = scale[members], bias[members]
                x = torch.addcmul(bias, F.layer_norm(x, x.shape[-1:], eps=1e-6), scale)
            x = F.relu(x)
        return self.out(x, members)


class VectorizedQNetwork(nn.Module):
    """The RLPD critics: num_qs LayerNorm MLPs on [obs, action]; Q of shape [members, batch]."""

    def __init__(self, obs_dim, action_dim, hidden_dim, num_qs):
        super().__init__()
        self.net = EnsembleMLP(num_qs, obs_dim + action_dim, hidden_dim, 3, 1, layer_norm=True)

    def forward(self, obs, actions, members=None):
        return self.net(torch.cat([obs, actions], -1), members).squeeze(-1)


class Actor(nn.Module):
    """Tanh-squashed diagonal Gaussian with a state-dependent log-std clipped to [-20, 2]."""

    def __init__(self, obs_dim, action_dim, hidden_dim):
        super().__init__()
        # 3 ReLU layers, the head is replaced below
        self.trunk = nn.Sequential(*mlp(obs_dim, hidden_dim, 3, 1)[:-1])
        self.mean = nn.Linear(hidden_dim, action_dim)
        self.log_std = nn.Linear(hidden_dim, action_dim)
        for head in (self.mean, self.log_std):
            flax_init_(head.weight.T, head.bias)

    def forward(self, obs):
        features = self.trunk(obs)
        return self.mean(features), self.log_std(features).clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs, generator=None):
        mean, log_std = self(obs)
        noise = torch.randn(mean.shape, device=mean.device, generator=generator)
        pre_tanh = mean + log_std.exp() * noise
        # the log-prob from the pre-tanh sample (never atanh of a saturated action), stably
        gaussian_log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        squash_correction = (2 * (np.log(2) - pre_tanh - F.softplus(-2 * pre_tanh))).sum(-1)
        return torch.tanh(pre_tanh), gaussian_log_prob - squash_correction

    def deterministic(self, obs):
        return torch.tanh(self(obs)[0])


# [shared:networks] end


# [shared:rnd] begin
class RND(nn.Module):
    """Random network distillation on [obs, action]: bonus = coef * mean (f(x) - g(x))^2."""

    def __init__(self, obs_dim, action_dim, hidden_dim, coef):
        super().__init__()
        self.coef = coef
        self.predictor = mlp(obs_dim + action_dim, hidden_dim, 3, 256)
        self.target = mlp(obs_dim + action_dim, hidden_dim, 3, 256).requires_grad_(False)

    def error(self, obs, actions):
        x = torch.cat([obs, actions], -1)
        return (self.predictor(x) - self.target(x)).pow(2).mean(-1)

    @torch.no_grad()
    def bonus(self, obs, actions):
        return self.coef * self.error(obs, actions)


# [shared:rnd] end


# [shared:reward-model] begin
class RewardModel(nn.Module):
    """Reward regressor and terminal-mask classifier on [obs, action], as a 2-member ensemble."""

    def __init__(self, obs_dim, action_dim, hidden_dim):
        super().__init__()
        self.net = EnsembleMLP(2, obs_dim + action_dim, hidden_dim, 3, 1, layer_norm=False)

    def forward(self, obs, actions):
        reward, mask_logit = self.net(torch.cat([obs, actions], -1)).squeeze(-1)
        return reward, mask_logit

    @torch.no_grad()
    def predict(self, obs, actions):
        """The predicted reward and the soft mask sigmoid(logit) that labels offline transitions."""
        reward, mask_logit = self(obs, actions)
        return reward, torch.sigmoid(mask_logit)

    @torch.no_grad()
    def mask(self, obs, actions):
        """The soft mask alone, for the `min` label: only the mask member runs."""
        return torch.sigmoid(self.net(torch.cat([obs, actions], -1), slice(1, 2))[0, :, 0])


def update_reward_model(reward_model, optimizer, online, num_slices):
    """An Adam step on each of `num_slices` slices of the newest online batch (no RND bonus)."""
    for obs, actions, rewards, masks in zip(*(x.chunk(num_slices) for x in online[:4])):
        reward, mask_logit = reward_model(obs, actions)
        reward_loss = F.mse_loss(reward, rewards)
        mask_loss = F.binary_cross_entropy_with_logits(mask_logit, masks)
        optimizer.zero_grad(set_to_none=True)
        # the two members share no weights: this equals two separate Adam updates
        (reward_loss + mask_loss).backward()
        optimizer.step()
    return reward_loss.detach(), mask_loss.detach()


# [shared:reward-model] end


# [shared:rlpd-agent] begin
class RLPDAgent(nn.Module):
    """The actor, the critics, their target and the log-temperature (`rlpd_update` trains them)."""

    def __init__(self, obs_dim, action_dim, hidden_dim, num_qs, init_temperature):
        super().__init__()
        self.actor = Actor(obs_dim, action_dim, hidden_dim)
        self.critic = VectorizedQNetwork(obs_dim, action_dim, hidden_dim, num_qs)
        self.critic_target = VectorizedQNetwork(obs_dim, action_dim, hidden_dim, num_qs)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(init_temperature))))

    def make_optimizers(self, args):
        # fused Adam: one kernel for all parameters instead of one per tensor
        return {
            "actor": torch.optim.Adam(self.actor.parameters(), lr=args.policy_lr, fused=True),
            "critic": torch.optim.Adam(self.critic.parameters(), lr=args.q_lr, fused=True),
            "alpha": torch.optim.Adam([self.log_alpha], lr=args.alpha_lr),
        }


def critic_loss_fn(agent, batch, next_actions, next_log_probs, members, alpha, args):
    with torch.no_grad():
        # REDQ-style target: the min over a random subset of the target critics
        next_q = agent.critic_target(batch.next_observations, next_actions, members).min(0).values
        if args.backup_entropy:
            next_q = next_q - alpha * next_log_probs
        target_q = batch.rewards + args.gamma * batch.masks * next_q
    q = agent.critic(batch.observations, batch.actions)
    return (q - target_q).pow(2).mean(), q.mean()


def actor_loss_fn(actor, critic, obs, alpha):
    actions, log_probs = actor.sample(obs)
    q = critic(obs, actions).mean(0)  # the mean over all critics, not the min
    return (alpha * log_probs - q).mean(), -log_probs.mean()


def rlpd_update(agent, optimizers, batch, args, loss_fns=(critic_loss_fn, actor_loss_fn)):
    """One update call: `utd_ratio` critic steps on consecutive minibatches, each followed by a Polyak
    step, then one actor and one temperature step on the last minibatch (SUPE's sac_learner.update)."""
    critic_loss, actor_loss = loss_fns
    alpha = agent.log_alpha.exp().detach()
    # the actor does not change during the critic steps: sample every next action at once
    with torch.no_grad():
        next_actions, next_log_probs = agent.actor.sample(batch.next_observations)
    critic_params = list(agent.critic.parameters())
    target_params = list(agent.critic_target.parameters())
    for i in range(args.utd_ratio):
        rows = slice(i * args.batch_size, (i + 1) * args.batch_size)
        minibatch = Batch(*(x[rows] for x in batch))
        members = torch.randperm(args.num_qs, device=alpha.device)[: args.num_min_qs]
        qf_loss, q_values = critic_loss(
            agent, minibatch, next_actions[rows], next_log_probs[rows], members, alpha, args
        )
        optimizers["critic"].zero_grad(set_to_none=True)
        qf_loss.backward()
        optimizers["critic"].step()
        with torch.no_grad():
            torch._foreach_lerp_(target_params, critic_params, args.tau)
    # the actor's loss moves the actor only: no critic weight gradients are computed
    agent.critic.requires_grad_(False)
    policy_loss, entropy = actor_loss(agent.actor, agent.critic, minibatch.observations, alpha)
    agent.critic.requires_grad_(True)
    optimizers["actor"].zero_grad(set_to_none=True)
    policy_loss.backward()
    optimizers["actor"].step()
    alpha_loss = agent.log_alpha.exp() * (entropy.detach() - args.target_entropy)
    optimizers["alpha"].zero_grad(set_to_none=True)
    alpha_loss.backward()
    optimizers["alpha"].step()
    losses = dict(qf_loss=qf_loss, q_values=q_values, actor_loss=policy_loss, entropy=entropy)
    losses.update(alpha_loss=alpha_loss, alpha=alpha)
    return {name: value.detach() for name, value in losses.items()}


def compile_loss_fns(setting, update_calls):
    """The two loss functions, torch.compiled (--compile: yes, no, or auto when the run is long
    enough to repay it): Inductor fuses LayerNorm, ReLU and loss arithmetic around the GEMMs."""
    if setting == "no" or (setting == "auto" and update_calls < 10_000):
        return critic_loss_fn, actor_loss_fn
    print("the losses compile at the first update (a minute the first time; --compile no: eager)")
    return torch.compile(critic_loss_fn), torch.compile(actor_loss_fn)


def set_matmul_precision(setting, device):
    """--matmul-precision for torch: TF32 on an NVIDIA GPU (cuBLAS, cuDNN for the GRUs) unless
    float32 is asked for; on a CPU float32 unless bf16 is (`high` gives oneDNN TF32 on AMX-FP16)."""
    if device.type == "cuda":
        torch.set_float32_matmul_precision("highest" if setting == "float32" else "high")
        torch.backends.cudnn.allow_tf32 = setting != "float32"
    else:
        torch.set_float32_matmul_precision("medium" if setting == "bf16" else "highest")


# [shared:rlpd-agent] end


# [shared:offline-labels] begin
def label_offline_batch(offline, args, min_reward, reward_model, rnd):
    """The optimistic labels of unlabeled data (--offline-relabel-type): reward = dataset minimum, RM
    prediction or dataset reward (`gt`), + the RND bonus (--rnd-offline); mask = the RM's terminal
    probability (the dataset's for `gt`). The RM labels before it trains, as in the reference."""
    if args.offline_relabel_type == "gt":
        rewards, masks = offline.rewards, offline.masks
    elif args.offline_relabel_type == "min":
        rewards = torch.full_like(offline.rewards, min_reward)
        masks = reward_model.mask(offline.observations, offline.actions)
    else:
        rewards, masks = reward_model.predict(offline.observations, offline.actions)
    if args.rnd_offline:
        rewards = rewards + rnd.bonus(offline.observations, offline.actions)
    return offline._replace(rewards=rewards, masks=masks)


def interleave(offline, online, num_minibatches):
    """Each minibatch gets its share of offline rows: [U*b_off], [U*b_on] -> [U*(b_off+b_on)]."""
    if offline is None:
        return online
    merged = []
    for offline_rows, online_rows in zip(offline, online):
        parts = [x.reshape(num_minibatches, -1, *x.shape[1:]) for x in (offline_rows, online_rows)]
        merged.append(torch.cat(parts, 1).reshape(-1, *offline_rows.shape[1:]))
    return Batch(*merged)


# [shared:offline-labels] end


# PLUMBING: the replay buffer (shared by the scripts)


# [shared:replay-buffer] begin
class Batch(NamedTuple):
    observations: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    # 0 where the transition ends in a terminal state, else 1 (timeouts bootstrap)
    masks: torch.Tensor
    next_observations: torch.Tensor


class ReplayBuffer:
    """Preallocated float32 transitions on the device; `sample` draws uniformly with replacement."""

    def __init__(self, obs_dim, action_dim, capacity, device):
        self.capacity, self.size = capacity, 0
        dims = dict(observations=obs_dim, actions=action_dim, rewards=1, masks=1)
        dims.update(next_observations=obs_dim)
        self.storage = {key: torch.zeros(capacity, dim, device=device) for key, dim in dims.items()}

    def add(self, obs, action, reward, mask, next_obs):
        index = self.size % self.capacity
        for key, value in zip(Batch._fields, (obs, action, reward, mask, next_obs)):
            self.storage[key][index] = torch.as_tensor(value, dtype=torch.float32)
        self.size += 1

    def extend(self, **arrays):
        count = len(arrays["observations"])
        for key, value in arrays.items():
            rows = torch.as_tensor(value, dtype=torch.float32).reshape(count, -1)
            self.storage[key][self.size : self.size + count] = rows
        self.size += count

    def sample(self, count):
        device = self.storage["rewards"].device
        index = torch.randint(min(self.size, self.capacity), (count,), device=device)
        batch = Batch(**{key: values[index] for key, values in self.storage.items()})
        return batch._replace(rewards=batch.rewards[:, 0], masks=batch.masks[:, 0])

    def state_dict(self):
        filled = min(self.size, self.capacity)
        return {
            "size": self.size,
            **{key: value[:filled].clone() for key, value in self.storage.items()},
        }

    def load_state_dict(self, state):
        self.size = 0
        self.extend(**{key: state[key] for key in self.storage})
        # the number ever added: where the next write of a full ring buffer goes
        self.size = state["size"]


# [shared:replay-buffer] end


if __name__ == "__main__":
    args = tyro.cli(Args)
    experiment.check_flags(args, FLAG_RANGES)
    task = tasks.resolve_task(args)

    # TRY NOT TO MODIFY: seeding
    # [shared:seeding] begin
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")
    set_matmul_precision(args.matmul_precision, device)
    # [shared:seeding] end

    env = tasks.make_env(task)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    if args.target_entropy is None:
        args.target_entropy = -action_dim / 2
    checkpoint = experiment.load_checkpoint(args.resume, os.path.basename(__file__), args)
    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    if checkpoint:  # a resumed run goes on in its own folder
        run_name = checkpoint["run_name"]

    # ALGO LOGIC: offline data, labelled optimistically at every sampled batch (read before any run folder exists)
    offline_buffer, dataset_min_reward = None, 0.0
    if args.offline_ratio > 0:
        dataset, data_task = tasks.load_dataset(
            task, env, args.dataset_id, args.dataset_path, args.ant
        )
        if data_task != task:  # the data was recorded on the D4RL ant
            task, env = data_task, tasks.make_env(data_task)
        rewards = tasks.training_reward(task, dataset.rewards)
        offline_buffer = ReplayBuffer(obs_dim, action_dim, len(rewards), device)
        offline_buffer.extend(
            observations=dataset.observations,
            actions=np.clip(dataset.actions, -1 + 1e-5, 1 - 1e-5),
            rewards=rewards,
            masks=1.0 - dataset.terminals,
            next_observations=dataset.next_observations,
        )
        dataset_min_reward = float(rewards.min())  # the pessimistic `min` label: -1 in the mazes
        del dataset
    online_buffer = ReplayBuffer(
        obs_dim, action_dim, args.buffer_size or args.total_timesteps, device
    )

    start_step = checkpoint["global_step"] if checkpoint else 0
    # what was logged at the checkpoint's step came before it
    purge_step = start_step + 1 if start_step else None
    # TRY NOT TO MODIFY: the run folder, its writer (and wandb), the evaluation env
    videos = f"videos/{run_name}" if args.capture_video else None  # each round's first episode
    eval_env = tasks.make_env(
        task, eval_env=True, video_folder=videos, video_every=args.eval_episodes
    )
    writer = experiment.open_run(args, run_name, args.resume is not None, purge_step, device)

    agent = RLPDAgent(obs_dim, action_dim, args.hidden_dim, args.num_qs, args.init_temperature).to(
        device
    )
    rnd = RND(obs_dim, action_dim, args.hidden_dim, args.rnd_coef).to(device)
    reward_model = RewardModel(obs_dim, action_dim, args.hidden_dim).to(device)
    optimizers = {
        **agent.make_optimizers(args),
        "rnd": torch.optim.Adam(rnd.predictor.parameters(), lr=3e-4, fused=True),
        "reward_model": torch.optim.Adam(reward_model.parameters(), lr=3e-4, fused=True),
    }
    loss_fns = compile_loss_fns(
        args.compile, update_calls=args.total_timesteps - args.learning_starts
    )
    offline_per_minibatch = round(args.batch_size * args.offline_ratio) if offline_buffer else 0
    online_per_minibatch = args.batch_size - offline_per_minibatch
    # the RM learns from the online rows of the agent's batches, when it labels something (the
    # reference trains it anyway)
    rm_labels_offline = offline_buffer is not None and args.offline_relabel_type != "gt"
    train_reward_model = rm_labels_offline and online_per_minibatch > 0
    free_cells = tasks.free_cells(task)
    visited_cells = set()

    # what the online phase trains, in every checkpoint and in --save-model's file
    modules = dict(agent=agent, rnd=rnd, reward_model=reward_model)
    episode_index = 0  # training episodes started: each has its own reset seed
    first_goal_step, last_eval_success = None, float("nan")
    # the newest online minibatch (the reward model trains on it) and the newest losses
    online, losses = None, {}
    if checkpoint:
        for name, module in modules.items():
            module.load_state_dict(checkpoint[name])
        for name, optimizer in optimizers.items():
            optimizer.load_state_dict(checkpoint["optimizers"][name])
        online_buffer.load_state_dict(checkpoint["online_buffer"])
        torch.set_rng_state(checkpoint["torch_rng"])
        experiment.set_numpy_rng_state(checkpoint["numpy_rng"])
        episode_index, first_goal_step = checkpoint["episode_index"], checkpoint["first_goal_step"]
        last_eval_success = checkpoint["last_eval_success"]
        visited_cells = set(checkpoint["visited_cells"])
        print(f"resumed {args.resume} at env step {start_step}")

    def checkpoint_state(step):
        return {
            "script": os.path.basename(__file__),
            "args": vars(args),
            "run_name": run_name,
            "phase": "online",
            "global_step": step,
            "episode_index": episode_index,
            **{name: module.state_dict() for name, module in modules.items()},
            "optimizers": {name: optimizer.state_dict() for name, optimizer in optimizers.items()},
            "online_buffer": online_buffer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "numpy_rng": experiment.numpy_rng_state(),
            "first_goal_step": first_goal_step,
            "last_eval_success": float(last_eval_success),
            "visited_cells": sorted(visited_cells),
        }

    def policy(obs, step_in_episode):
        return agent.actor.deterministic(torch.as_tensor(obs, device=device)[None])[0].cpu().numpy()

    # ALGO LOGIC: online phase (the x-axis is the number of env steps taken, as for every script)
    needs_reset, global_step = True, start_step
    progress = experiment.Progress(writer, args, run_name, start_step)
    # the checkpoint's step had its evaluation before the checkpoint was written
    next_eval = experiment.next_multiple(start_step, args.eval_frequency) if checkpoint else 0
    next_checkpoint = experiment.next_multiple(start_step, args.checkpoint_frequency)
    while True:
        if global_step >= next_eval or global_step >= args.total_timesteps:
            # [shared:evaluation] begin
            round_seed = tasks.episode_seed(args.seed, 1, global_step)
            returns, lengths, successes = experiment.evaluate(
                task, eval_env, policy, args.eval_episodes, round_seed
            )
            last_eval_success = successes.mean()
            writer.add_scalar("eval/episodic_return", returns.mean(), global_step)
            writer.add_scalar("eval/episodic_length", lengths.mean(), global_step)
            writer.add_scalar("eval/success_rate", last_eval_success, global_step)
            if free_cells:
                writer.add_scalar(
                    "charts/coverage", len(visited_cells) / len(free_cells), global_step
                )
            next_eval = experiment.next_multiple(global_step, args.eval_frequency)
            # [shared:evaluation] end
        if global_step >= args.total_timesteps:
            break
        # [shared:episode-start] begin
        if needs_reset:
            # at an episode start, so resuming is exact
            if global_step >= next_checkpoint:
                path = f"runs/{run_name}/checkpoint.pt"
                experiment.save_checkpoint(path, checkpoint_state(global_step))
                next_checkpoint += args.checkpoint_frequency
            # every training episode has its own seed: a resumed run replays the same episodes
            obs, _ = env.reset(seed=tasks.episode_seed(args.seed, 0, episode_index))
            episode_index, needs_reset = episode_index + 1, False
        # [shared:episode-start] end

        obs_tensor, step_before = torch.as_tensor(obs, device=device)[None], global_step
        if global_step < args.learning_starts:
            action = (torch.rand(action_dim) * 2 - 1).numpy()
        else:
            with torch.no_grad():
                action = agent.actor.sample(obs_tensor)[0][0].cpu().numpy()
        if free_cells:
            visited_cells.add(tuple(int(v[0]) for v in tasks.maze_cell_of(task, obs[:2])))
        next_obs, reward, terminated, truncated, info = env.step(action)
        # TRY NOT TO MODIFY: bootstrap through timeouts, not through terminal states
        online_buffer.add(
            obs, action, tasks.training_reward(task, reward), 1.0 - float(terminated), next_obs
        )
        newest = (obs_tensor, torch.as_tensor(action, dtype=torch.float32, device=device)[None])
        global_step += 1
        # [shared:episode-end] begin
        if tasks.episode_success(task, info) and first_goal_step is None:
            first_goal_step = global_step
            writer.add_scalar("charts/first_goal_env_step", first_goal_step, global_step)
        obs = next_obs
        if terminated or truncated:
            writer.add_scalar("charts/episodic_return", info["episode"]["r"], global_step)
            writer.add_scalar("charts/episodic_length", info["episode"]["l"], global_step)
            writer.add_scalar(
                "charts/episodic_success", float(tasks.episode_success(task, info)), global_step
            )
            needs_reset = True
        # [shared:episode-end] end

        # ALGO LOGIC: training, one update call (UTD critic minibatches) per env step
        if step_before >= args.learning_starts:
            online = online_buffer.sample(args.utd_ratio * online_per_minibatch)
            offline = None
            # ExPLORe: optimistic offline reward = pessimistic label + RND novelty
            if offline_buffer is not None:
                offline = offline_buffer.sample(args.utd_ratio * offline_per_minibatch)
                offline = label_offline_batch(offline, args, dataset_min_reward, reward_model, rnd)
            online_rewards = online.rewards
            if args.rnd_online:  # the novelty bonus on online data too
                online_rewards = online_rewards + rnd.bonus(online.observations, online.actions)
            batch = interleave(offline, online._replace(rewards=online_rewards), args.utd_ratio)
            losses = rlpd_update(agent, optimizers, batch, args, loss_fns)
        if step_before >= args.rm_learning_starts and online is not None and train_reward_model:
            losses["rm_reward_loss"], losses["rm_mask_loss"] = update_reward_model(
                reward_model, optimizers["reward_model"], online, args.utd_ratio
            )
        if step_before >= args.rnd_learning_starts:  # RND trains on the single newest transition
            # [shared:rnd-step] begin
            rnd_loss = rnd.error(*newest).mean()
            optimizers["rnd"].zero_grad(set_to_none=True)
            rnd_loss.backward()
            optimizers["rnd"].step()
            losses["rnd_loss"] = rnd_loss.detach()
            # [shared:rnd-step] end

        # TRY NOT TO MODIFY: losses and SPS every 100 env steps, a console line every 1,000
        progress.log(
            step_before, global_step, losses, checkpoint_state, last_eval_success, first_goal_step
        )

    if args.save_model:
        model_path = f"runs/{run_name}/{args.exp_name}.pt"
        weights = {name: module.state_dict() for name, module in modules.items()}
        torch.save({"args": vars(args), **weights}, model_path)
        print(f"model saved to {model_path}")
    progress.done(global_step, last_eval_success, first_goal_step)
    env.close()
    eval_env.close()
    writer.close()
