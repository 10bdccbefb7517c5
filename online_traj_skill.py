"""Online w/ Trajectory Skill: SUPE's skills, but the high-level agent learns from online data only.

The same trajectory-segment VAE skills as supe.py (pretrained here, or loaded from supe.py's skills.pt), the same
high-level RLPD agent with an online RND bonus, and no offline data during online learning: the SPiRL-like baseline of
SUPE, improved as in the paper (no KL to the prior; a tanh-squashed policy with entropy regularisation, plus RND).
Paper: "Leveraging Skills from Unlabeled Prior Data for Efficient Online Exploration" (arXiv 2410.18076), baseline
"Online w/ Trajectory Skill"; reference: aarontrinh02/MoSAUD @ 290ab07, train_finetuning_supe.py --offline_ratio=0.
Docs: docs/online_traj_skill.md
Usage: python online_traj_skill.py --env antmaze-large-diverse-v2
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

    # Algorithm specific arguments: the offline skill phase
    offline_steps: int = 1_000_000
    """gradient steps of skill (VAE) pretraining"""
    skill_checkpoint: Optional[str] = None
    """load pretrained skills from this skills.pt and skip pretraining"""
    skill_dim: int = 8
    """size of the skill latent z"""
    skill_horizon: int = 4
    """H: low-level steps per skill (segment length)"""
    vae_hidden_dim: int = 256
    """width of the VAE's MLPs and of each GRU direction"""
    vae_lr: float = 3e-4
    """the learning rate of the skill VAE"""
    vae_batch_size: int = 256
    """segments per VAE gradient step"""
    kl_coef: float = 0.1
    """weight of KL(q(z|segment) || p(z|s_0)) in the VAE loss"""
    vae_log_frequency: int = 1_000
    """log the VAE losses every N offline steps"""

    # Algorithm specific arguments: the online high-level agent
    total_timesteps: int = 300_000
    """total environment (low-level) steps of online training"""
    learning_starts: int = 5_000
    """env steps of skills sampled from the prior before the first update"""
    buffer_size: Optional[int] = None
    """capacity of the online high-level buffer (default: total_timesteps, so nothing is evicted)"""
    batch_size: int = 256
    """the critic minibatch size"""
    utd_ratio: int = 20
    """critic minibatches per update call; the actor and temperature step once per call"""
    updates_per_step: int = 4
    """update calls per high-level step (4 x UTD 20 = the 20 critic steps per env step of ExPLORe)"""
    gamma: float = 0.99
    """discount per high-level step in the TD target, and per low-level step inside a skill (as the reference)"""
    tau: float = 0.005
    """target network Polyak rate"""
    policy_lr: float = 3e-4
    """the learning rate of the high-level actor"""
    q_lr: float = 3e-4
    """the learning rate of the critic ensemble"""
    alpha_lr: float = 3e-4
    """the learning rate of the entropy temperature"""
    hidden_dim: int = 256
    """width of the high-level actor, critics and RND"""
    num_qs: int = 10
    """number of critics in the ensemble"""
    num_min_qs: Optional[int] = None
    """random target critics the TD target takes the min over (default: 1 mazes, 2 manipulation)"""
    init_temperature: Optional[float] = None
    """initial entropy temperature alpha (default: 0.05 mazes, 1.0 kitchen, cube and scene)"""
    target_entropy: Optional[float] = None
    """the entropy target (default: -skill_dim / 2)"""
    backup_entropy: bool = False
    """subtract the entropy term in the TD target (off in every SUPE run)"""
    rnd_coef: float = 8.0
    """RND bonus coefficient on (s, tanh z)"""
    rnd_online: bool = True
    """add the RND bonus to online rewards"""
    rnd_learning_starts: int = 10_000
    """env step from which the RND predictor trains (on the newest high-level transition)"""


# the values each numeric flag may take, checked before anything is created (experiment.py adds the
# flags every script has)
FLAG_RANGES = {
    "[1, inf)": "buffer_size batch_size utd_ratio updates_per_step hidden_dim num_qs num_min_qs"
    " offline_steps skill_dim skill_horizon vae_hidden_dim vae_batch_size"
    " vae_log_frequency",
    "[0, inf)": "total_timesteps learning_starts rnd_coef rnd_learning_starts kl_coef",
    "(0, inf)": "policy_lr q_lr alpha_lr init_temperature vae_lr",
    "(0, 1)": "gamma",
    "(0, 1]": "tau",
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


# [shared:segments] begin
def segment_starts(episode_ends, horizon):
    """Start indices t whose segment t..t+H-1 stays in one episode (which may end at t+H-1)."""
    ends_before = np.concatenate([[0], np.cumsum(episode_ends, dtype=np.int64)])  # in 0..t-1
    count = max(len(episode_ends) - horizon + 1, 0)
    # no episode end among t..t+H-2
    return np.flatnonzero(ends_before[horizon - 1 : horizon - 1 + count] == ends_before[:count])


@torch.no_grad()
def run_skill(env, act, obs, skill, task, horizon, gamma, device):
    """One high-level step: up to H actions of `act(obs, skill)` (fewer if the episode ends), and
    the reward sum_k gamma^k r_k of the executed steps."""
    reward, positions = 0.0, []
    for k in range(horizon):
        positions.append(obs[:2])
        action = act(torch.as_tensor(obs, device=device)[None], skill)[0].cpu().numpy()
        obs, env_reward, terminated, truncated, info = env.step(action)
        reward += gamma**k * tasks.training_reward(task, env_reward)
        if terminated or truncated:
            break
    return obs, reward, terminated, truncated, info, k + 1, positions


# [shared:segments] end


# [shared:skill-vae] begin
def lecun_normal_(weight):
    """Flax's lecun_normal: truncated normal of variance 1/fan_in (torch's weight is [out, in])."""
    # std of a unit normal truncated at +-2
    std = (1.0 / weight.shape[1]) ** 0.5 / 0.87962566103423978
    nn.init.trunc_normal_(weight, std=std, a=-2 * std, b=2 * std)


class GaussianMLP(nn.Module):
    """The prior and the decoder: 2 ReLU layers -> mean and clipped log-std heads (small init)."""

    def __init__(self, in_dim, out_dim, hidden_dim):
        super().__init__()
        self.trunk = nn.Sequential(*mlp(in_dim, hidden_dim, 2, 1)[:-1])
        self.mean, self.log_std = nn.Linear(hidden_dim, out_dim), nn.Linear(hidden_dim, out_dim)
        # flax variance_scaling(0.01, fan_avg, uniform) = xavier bound x 0.1
        for head in (self.mean, self.log_std):
            flax_init_(head.weight.T, head.bias)
            head.weight.data.mul_(0.1)

    def forward(self, x):
        features = self.trunk(x)
        return self.mean(features), self.log_std(features).clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, x, generator=None):
        mean, log_std = self(x)
        return mean + log_std.exp() * torch.randn(
            mean.shape, device=mean.device, generator=generator
        )


def _no_reset_and_update_gradient(grad):
    hidden = grad.shape[0] // 3
    return torch.cat([torch.zeros_like(grad[: 2 * hidden]), grad[2 * hidden :]])


class SkillEncoder(nn.Module):
    """q(z | s_0..s_H-1, a_0..a_H-1): a per-step obs MLP + action, bidirectional 2-layer GRU."""

    def __init__(self, obs_dim, action_dim, hidden_dim, skill_dim, horizon):
        super().__init__()
        self.obs_mlp = nn.Sequential(*mlp(obs_dim, hidden_dim, 2, 1)[:-1])
        self.gru = nn.GRU(
            hidden_dim + action_dim, hidden_dim, num_layers=2, bidirectional=True, batch_first=True
        )
        self.head = nn.Linear(horizon * 2 * hidden_dim, 2 * skill_dim)
        flax_init_(self.head.weight.T, self.head.bias)
        # flax GRUCell: lecun-normal input, orthogonal recurrent kernels
        for name, weight in self.gru.named_parameters():
            if name.startswith("weight_ih"):
                for block in weight.data.chunk(3):
                    lecun_normal_(block)
            elif name.startswith("weight_hh"):
                for block in weight.data.chunk(3):
                    nn.init.orthogonal_(block)
            else:
                nn.init.zeros_(weight)
                # flax has no recurrent bias for the r and z gates: keep those at 0
                if name.startswith("bias_hh"):
                    weight.register_hook(_no_reset_and_update_gradient)

    def forward(self, observations, actions):
        features = torch.cat([self.obs_mlp(observations), actions], -1)  # [B, H, hidden + action]
        outputs, _ = self.gru(features)  # [B, H, 2 * hidden], zero initial state
        # the second half is a log-variance
        mean, log_var = self.head(outputs.flatten(1)).chunk(2, -1)
        return mean, log_var


class SkillVAE(nn.Module):
    """Encoder q(z|segment), state-conditioned prior p(z|s_0), decoder pi(a|s, z): SUPE's OPAL."""

    def __init__(self, obs_dim, action_dim, hidden_dim, skill_dim, horizon):
        super().__init__()
        self.encoder = SkillEncoder(obs_dim, action_dim, hidden_dim, skill_dim, horizon)
        self.prior = GaussianMLP(obs_dim, skill_dim, hidden_dim)
        self.decoder = GaussianMLP(obs_dim + skill_dim, action_dim, hidden_dim)

    def act(self, obs, skill, generator=None):
        """A low-level action: a decoder sample clipped to [-1, 1] (at evaluation too)."""
        return self.decoder.sample(torch.cat([obs, skill], -1), generator).clamp(-1.0, 1.0)


def gaussian_kl(mean_q, log_std_q, mean_p, log_std_p):
    """KL(N(mean_q, std_q) || N(mean_p, std_p)) of diagonal Gaussians, summed over the last dim."""
    var_q, var_p = (2 * log_std_q).exp(), (2 * log_std_p).exp()
    return (log_std_p - log_std_q + (var_q + (mean_q - mean_p).pow(2)) / (2 * var_p) - 0.5).sum(-1)


def vae_loss(vae, observations, actions, kl_coef):
    """-log pi(a_t | s_t, z) averaged over (B, H) + kl_coef * KL(q(z|segment) || p(z|s_0))."""
    mean_q, log_var_q = vae.encoder(observations, actions)
    log_std_q = 0.5 * log_var_q
    skill = mean_q + log_std_q.exp() * torch.randn_like(mean_q)
    skills = skill[:, None].expand(-1, observations.shape[1], -1)  # the same z at every step
    mean_a, log_std_a = vae.decoder(torch.cat([observations, skills], -1))
    log_prob = (
        -0.5 * ((actions - mean_a) / log_std_a.exp()).pow(2) - log_std_a - 0.5 * np.log(2 * np.pi)
    ).sum(-1)
    recon_loss = -log_prob.mean()
    # trains the prior too
    kl_loss = gaussian_kl(mean_q, log_std_q, *vae.prior(observations[:, 0])).mean()
    return recon_loss + kl_coef * kl_loss, recon_loss.detach(), kl_loss.detach()


# the skills.pt kind that supe.py and online_traj_skill.py write and read
SKILL_KIND = "trajectory-VAE"


def skill_settings(args, task, obs_dim, action_dim):
    """What shapes the skills; a skills.pt made with other values is refused."""
    settings = dict(obs_dim=obs_dim, action_dim=action_dim, skill_dim=args.skill_dim)
    settings.update(skill_horizon=args.skill_horizon, vae_hidden_dim=args.vae_hidden_dim)
    return dict(skill_maze=tasks.skill_maze(task), **settings)


def draw_distinct(n, k):
    """k distinct indices in [0, n), uniform over the k-subsets (the reference's draw without
    replacement), without permuting all n every step: draw k, then redraw the duplicates (rare)."""
    if 2 * k > n:  # duplicates would be common: a permutation is then the cheaper draw
        return torch.randperm(n)[:k]
    chosen = torch.randint(n, (k,))
    while (distinct := chosen.unique()).numel() < k:
        chosen = torch.cat([distinct, torch.randint(n, (k - distinct.numel(),))])
    return chosen


def pretrain_skills(vae, dataset, starts, args, run_name, device, resume=None):
    """The offline phase: `offline_steps` Adam steps on batches of segments (without replacement),
    logged to runs/<run>/pretraining; with --checkpoint-frequency N, a checkpoint every N steps."""
    if len(starts) == 0:
        experiment.fail(
            f"the offline data has no {args.skill_horizon}-step segment inside one episode: lower --skill-horizon"
        )
    optimizer = torch.optim.Adam(vae.parameters(), lr=args.vae_lr)
    first_step = resume["offline_step"] + 1 if resume else 1
    if resume:
        vae.load_state_dict(resume["skills"])
        optimizer.load_state_dict(resume["skills_optimizer"])
        torch.set_rng_state(resume["torch_rng"])  # nothing below draws before the first step
        print(f"resumed {args.resume} at offline step {resume['offline_step']}")
    observations = torch.as_tensor(dataset.observations)
    # as the reference's D4RLDataset
    actions = torch.as_tensor(np.clip(dataset.actions, -1 + 1e-5, 1 - 1e-5))
    starts, offsets = torch.as_tensor(starts), torch.arange(args.skill_horizon)
    batch_size = min(args.vae_batch_size, len(starts))  # fewer segments: all of them
    script, log_frequency = os.path.basename(__file__), args.vae_log_frequency
    progress = experiment.OfflineProgress(args, run_name, script, first_step, log_frequency)
    for offline_step in range(first_step, args.offline_steps + 1):
        index = starts[draw_distinct(len(starts), batch_size)][:, None] + offsets  # [batch, H]
        loss, recon_loss, kl_loss = vae_loss(
            vae, observations[index].to(device), actions[index].to(device), args.kl_coef
        )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        progress.log(offline_step, {"recon_loss": recon_loss, "kl_loss": kl_loss})
        if args.checkpoint_frequency and offline_step % args.checkpoint_frequency == 0:
            state = dict(skills=vae.state_dict(), skills_optimizer=optimizer.state_dict())
            progress.save_checkpoint(offline_step, state | {"torch_rng": torch.get_rng_state()})
    progress.writer.close()


# [shared:skill-vae] end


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
    experiment.check_skill_horizon(task, args.skill_horizon)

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
        args.target_entropy = -args.skill_dim / 2
    resumed = experiment.load_checkpoint(args.resume, os.path.basename(__file__), args)
    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    if resumed:  # a resumed run goes on in its own folder, on the ant its data picked
        run_name = resumed["run_name"]
        task, env = experiment.on_the_checkpoints_ant(task, env, resumed)

    # ALGO LOGIC: offline phase, the skills (the only use of the offline data in this baseline)
    vae = SkillVAE(obs_dim, action_dim, args.vae_hidden_dim, args.skill_dim, args.skill_horizon)
    vae.to(device)
    # a checkpoint of the offline phase resumes pretraining; one of the online phase holds the skills
    resume_pretraining = resumed if resumed and resumed["phase"] == "offline" else None
    checkpoint = resumed if resumed and resumed["phase"] == "online" else None
    pretrain = not (checkpoint or args.skill_checkpoint)
    if checkpoint:
        vae.load_state_dict(checkpoint["vae"])
    dataset, starts = None, None
    if pretrain:
        dataset, data_task = tasks.load_dataset(
            task, env, args.dataset_id, args.dataset_path, args.ant
        )
        if data_task != task:  # the data was recorded on the D4RL ant
            task, env = data_task, tasks.make_env(data_task)
        starts = segment_starts(dataset.episode_ends, args.skill_horizon)
        print(f"{len(starts):,} segments of {args.skill_horizon} steps")
    # the skills must match the maze and ant of the data
    expected = skill_settings(args, task, obs_dim, action_dim)
    if args.skill_checkpoint and not checkpoint:
        experiment.load_skills(args.skill_checkpoint, vae, SKILL_KIND, expected)
        print(f"skills loaded from {args.skill_checkpoint}, pretraining skipped")
    start_step = checkpoint["global_step"] if checkpoint else 0
    # what was logged at the checkpoint's step came before it
    purge_step = start_step + 1 if start_step else None
    # TRY NOT TO MODIFY: the run folder, its writer (and wandb), the evaluation env
    videos = f"videos/{run_name}" if args.capture_video else None  # each round's first episode
    eval_env = tasks.make_env(
        task, eval_env=True, video_folder=videos, video_every=args.eval_episodes
    )
    writer = experiment.open_run(args, run_name, args.resume is not None, purge_step, device)

    if pretrain:
        pretrain_skills(vae, dataset, starts, args, run_name, device, resume_pretraining)
        experiment.save_skills(f"runs/{run_name}/skills.pt", SKILL_KIND, expected, args, vae)
    vae.requires_grad_(False)

    del dataset
    capacity = args.buffer_size or args.total_timesteps
    online_buffer = ReplayBuffer(obs_dim, args.skill_dim, capacity, device)

    # ALGO LOGIC: the online high-level agent over tanh-squashed skills
    agent = RLPDAgent(obs_dim, args.skill_dim, args.hidden_dim, args.num_qs, args.init_temperature)
    agent.to(device)
    rnd = RND(obs_dim, args.skill_dim, args.hidden_dim, args.rnd_coef).to(device)
    optimizers = {
        **agent.make_optimizers(args),
        "rnd": torch.optim.Adam(rnd.predictor.parameters(), lr=3e-4, fused=True),
    }
    skill_steps = (args.total_timesteps - args.learning_starts) // args.skill_horizon
    update_calls = skill_steps * args.updates_per_step
    loss_fns = compile_loss_fns(args.compile, update_calls)
    free_cells = tasks.free_cells(task)
    visited_cells = set()
    horizon, tanh_bound = args.skill_horizon, 1 - 1e-5

    # what the online phase trains, in every checkpoint and in --save-model's file
    modules = dict(agent=agent, rnd=rnd)
    episode_index = 0  # training episodes started: each has its own reset seed
    first_goal_step, last_eval_success = None, float("nan")
    losses = {}  # the newest losses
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
            "vae": vae.state_dict(),
            "optimizers": {name: optimizer.state_dict() for name, optimizer in optimizers.items()},
            "online_buffer": online_buffer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "numpy_rng": experiment.numpy_rng_state(),
            "first_goal_step": first_goal_step,
            "last_eval_success": float(last_eval_success),
            "visited_cells": sorted(visited_cells),
            "ant": task.ant,
        }

    eval_generator = torch.Generator(device=device)

    # the evaluation policy: the deterministic high level picks a skill every H steps (kept in
    # policy.skill), the decoder samples the actions (as the reference)
    def policy(obs, step_in_episode):
        obs = torch.as_tensor(obs, device=device)[None]
        if step_in_episode % horizon == 0:
            skill = agent.actor.deterministic(obs).clamp(-tanh_bound, tanh_bound)
            policy.skill = torch.atanh(skill)
        return vae.act(obs, policy.skill, eval_generator)[0].cpu().numpy()

    # ALGO LOGIC: online phase (the x-axis is the env step, as for every script)
    needs_reset, global_step = True, start_step
    progress = experiment.Progress(writer, args, run_name, start_step)
    # the checkpoint's step had its evaluation check already (skill steps jump past multiples of eval_frequency)
    next_eval = experiment.next_multiple(start_step, args.eval_frequency) if checkpoint else 0
    next_checkpoint = experiment.next_multiple(start_step, args.checkpoint_frequency)
    while True:
        if global_step >= next_eval or global_step >= args.total_timesteps:
            # the decoder's evaluation samples
            eval_generator.manual_seed(tasks.episode_seed(args.seed, 2, global_step))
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
        with torch.no_grad():
            # warm-up: skills from the state-conditioned prior
            if global_step < args.learning_starts:
                action = torch.tanh(vae.prior.sample(obs_tensor)).clamp(-tanh_bound, tanh_bound)
            else:
                action = agent.actor.sample(obs_tensor)[0].clamp(-tanh_bound, tanh_bound)
        # the meta-step: H decoder steps; the reward sums gamma^k r_k over the executed steps only (docs/supe.md)
        next_obs, reward, terminated, truncated, info, steps, positions = run_skill(
            env, vae.act, obs, torch.atanh(action), task, horizon, args.gamma, device
        )
        # TRY NOT TO MODIFY: bootstrap through timeouts, not through terminal states
        online_buffer.add(obs, action[0], reward, 1.0 - float(terminated), next_obs)
        newest = (obs_tensor, action)
        global_step += steps
        for position in positions if free_cells else ():
            visited_cells.add(tuple(int(v[0]) for v in tasks.maze_cell_of(task, position)))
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

        # ALGO LOGIC: training, `updates_per_step` update calls per high-level step
        if step_before >= args.learning_starts:
            # every minibatch is online data: no offline segments here
            for _ in range(args.updates_per_step):
                online = online_buffer.sample(args.utd_ratio * args.batch_size)
                if args.rnd_online:
                    online = online._replace(
                        rewards=online.rewards + rnd.bonus(online.observations, online.actions)
                    )
                losses = rlpd_update(agent, optimizers, online, args, loss_fns)
        # RND trains on the single newest high-level transition
        if step_before >= args.rnd_learning_starts:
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
        torch.save({"args": vars(args), **weights, "vae": vae.state_dict()}, model_path)
        print(f"model saved to {model_path}")
    progress.done(global_step, last_eval_success, first_goal_step, args.skill_horizon)
    env.close()
    eval_env.close()
    writer.close()
