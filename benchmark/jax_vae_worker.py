"""JAX timing worker of the official SUPE skill-VAE training step (OPAL's `update_vae`), for benchmark/vae_vs_jax.py.

Written from a description of the official structure, in flax/optax: a per-step obs MLP 256-256, the raw action
concatenated, two stacked bidirectional GRU layers (flax `GRUCell` under `nn.scan`, zero initial state), the H outputs
flattened into one Dense to the mean and log-variance of q(z|tau); a Gaussian MLP prior p(z|s_0) and decoder
pi(a|s, z) (256-256, log-std clipped to [-20, 2], no tanh); loss -log pi averaged over (B, H) + 0.1 KL(q || p); one
optax Adam (lr 3e-4) over all the VAE's parameters, the whole step jitted. It runs in a venv of its own (jax, flax,
optax, numpy) and imports nothing from the repository.

Protocol (benchmark/vs_jax.py's): after compiling and warming up it prints `{"ready": true}`, then answers each stdin
line `{"cmd": "time", "n": N, "what": PIECE}` with `{"times": [seconds per call]}`; `{"cmd": "quit"}` exits. Pieces:
`vae_step` (draw a batch of segments on the host with numpy, as a replay sample, transfer it, one jitted update,
blocked on) and `sample` (the host draw alone).

    OBS_DIM=29 ACTION_DIM=8 HORIZON=4 BATCH=256 SKILL_DIM=8 HIDDEN=256 DATASET=1000000 python jax_vae_worker.py

DATASET is the number of synthetic transitions segments are drawn from (episodes of EPISODE=1000 steps; a segment
stays inside one episode).
"""

import json
import os
import sys
import time
from functools import partial

try:
    import flax.linen as nn
    import jax
    import jax.numpy as jnp
except ImportError as missing:  # started by hand, outside the JAX venv
    print(
        f"error: {missing}: benchmark/vae_vs_jax.py runs this worker with the venv of --jax-python",
        file=sys.stderr,
    )
    sys.exit(2)
import numpy as np
import optax
from flax.training.train_state import TrainState

SIZES = dict(
    OBS_DIM=29,
    ACTION_DIM=8,
    HORIZON=4,
    BATCH=256,
    SKILL_DIM=8,
    HIDDEN=256,
    DATASET=1_000_000,
    EPISODE=1000,
)
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
LEARNING_RATE, KL_COEF = 3e-4, 0.1
dense_init = nn.initializers.xavier_uniform
head_init = nn.initializers.variance_scaling(0.01, "fan_avg", "uniform")


class MLP(nn.Module):
    """Dense-ReLU per width, the ReLU after the last layer too."""

    widths: tuple

    @nn.compact
    def __call__(self, x):
        for width in self.widths:
            x = nn.relu(nn.Dense(width, kernel_init=dense_init())(x))
        return x


class GaussianMLP(nn.Module):
    """The prior and the decoder: MLP, then mean and log-std heads, the log-std clipped."""

    hidden: int
    out_dim: int

    @nn.compact
    def __call__(self, x):
        features = MLP((self.hidden, self.hidden))(x)
        mean = nn.Dense(self.out_dim, kernel_init=head_init)(features)
        log_std = nn.Dense(self.out_dim, kernel_init=head_init)(features)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class BidirectionalGRU(nn.Module):
    """One layer: a GRUCell scanned forward and one scanned backward over the time axis, outputs [fwd, bwd] per step."""

    hidden: int

    @nn.compact
    def __call__(self, x):  # [B, H, D] -> [B, H, 2 * hidden]
        carry = jnp.zeros((x.shape[0], self.hidden), x.dtype)
        outputs = []
        for name, reverse in (("forward", False), ("backward", True)):
            cell = nn.scan(
                nn.GRUCell,
                variable_broadcast="params",
                split_rngs={"params": False},
                in_axes=1,
                out_axes=1,
                reverse=reverse,
            )
            outputs.append(cell(features=self.hidden, name=name)(carry, x)[1])
        return jnp.concatenate(outputs, -1)


class Encoder(nn.Module):
    """q(z | s_0..s_H-1, a_0..a_H-1): mean and log-variance."""

    hidden: int
    skill_dim: int

    @nn.compact
    def __call__(self, observations, actions):
        x = jnp.concatenate([MLP((self.hidden, self.hidden))(observations), actions], -1)
        for _ in range(2):
            x = BidirectionalGRU(self.hidden)(x)
        out = nn.Dense(2 * self.skill_dim, kernel_init=dense_init())(x.reshape(x.shape[0], -1))
        return jnp.split(out, 2, -1)


class VAE(nn.Module):
    """Encoder, state-conditioned prior and decoder."""

    hidden: int
    skill_dim: int
    action_dim: int

    def setup(self):
        self.encoder = Encoder(self.hidden, self.skill_dim)
        self.prior = GaussianMLP(self.hidden, self.skill_dim)
        self.decoder = GaussianMLP(self.hidden, self.action_dim)

    def __call__(self, observations, actions, noise):
        """Encoder, prior and decoder outputs for one reparameterised z per segment."""
        mean_q, log_var_q = self.encoder(observations, actions)
        skill = mean_q + jnp.exp(0.5 * log_var_q) * noise
        repeated = jnp.broadcast_to(skill[:, None], (*observations.shape[:2], skill.shape[-1]))
        mean_a, log_std_a = self.decoder(jnp.concatenate([observations, repeated], -1))
        mean_p, log_std_p = self.prior(observations[:, 0])
        return mean_q, 0.5 * log_var_q, mean_p, log_std_p, mean_a, log_std_a


def gaussian_log_prob(x, mean, log_std):
    return jnp.sum(
        -0.5 * ((x - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1
    )


def gaussian_kl(mean_q, log_std_q, mean_p, log_std_p):
    var_q, var_p = jnp.exp(2 * log_std_q), jnp.exp(2 * log_std_p)
    return jnp.sum(log_std_p - log_std_q + (var_q + (mean_q - mean_p) ** 2) / (2 * var_p) - 0.5, -1)


@partial(jax.jit, static_argnames="skill_dim")
def update_vae(state, key, observations, actions, skill_dim):
    """One Adam step on a batch of segments [B, H, ...]; the noise of z drawn from `key`."""
    key, noise_key = jax.random.split(key)
    noise = jax.random.normal(noise_key, (observations.shape[0], skill_dim))
    batch = observations, actions

    def loss_fn(params):
        mean_q, log_std_q, mean_p, log_std_p, mean_a, log_std_a = state.apply_fn(
            {"params": params}, *batch, noise
        )
        recon = -gaussian_log_prob(batch[1], mean_a, log_std_a).mean()
        kl = gaussian_kl(mean_q, log_std_q, mean_p, log_std_p).mean()
        return recon + KL_COEF * kl, {"recon_loss": recon, "kl_loss": kl}

    grads, info = jax.grad(loss_fn, has_aux=True)(state.params)
    return state.apply_gradients(grads=grads), key, info


def refuse(message):
    """One line and exit code 2, as the repository's scripts do."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def main():
    if sys.argv[1:]:
        refuse(f"jax_vae_worker.py takes no arguments (sizes come from {', '.join(SIZES)})")
    try:
        sizes = {name: int(os.environ.get(name, default)) for name, default in SIZES.items()}
    except ValueError as error:
        refuse(f"the sizes {', '.join(SIZES)} must be integers ({error})")
    if min(sizes.values()) < 1:
        refuse(f"the sizes must be positive: {sizes}")
    obs_dim, action_dim, horizon, batch = (
        sizes["OBS_DIM"],
        sizes["ACTION_DIM"],
        sizes["HORIZON"],
        sizes["BATCH"],
    )
    rng = np.random.default_rng(0)  # the same synthetic data as the torch worker
    np.random.seed(0)
    observations = rng.standard_normal((sizes["DATASET"], obs_dim), dtype=np.float32)
    actions = np.clip(
        rng.uniform(-1, 1, (sizes["DATASET"], action_dim)).astype(np.float32), -1 + 1e-5, 1 - 1e-5
    )
    t = np.arange(sizes["DATASET"] - horizon + 1)
    starts = t[t % sizes["EPISODE"] <= sizes["EPISODE"] - horizon]  # segments inside one episode
    offsets = np.arange(horizon)

    model = VAE(sizes["HIDDEN"], sizes["SKILL_DIM"], action_dim)
    init_key, key = jax.random.split(jax.random.PRNGKey(0))
    dummy = (
        jnp.zeros((1, horizon, obs_dim)),
        jnp.zeros((1, horizon, action_dim)),
        jnp.zeros((1, sizes["SKILL_DIM"])),
    )
    params = model.init(init_key, *dummy)["params"]
    state = {
        "vae": TrainState.create(apply_fn=model.apply, params=params, tx=optax.adam(LEARNING_RATE)),
        "key": key,
    }

    def sample():
        # as the reference's chunk sampler: numpy's global RNG, without replacement (it permutes all starts each time)
        # [B, H]
        index = starts[np.random.choice(len(starts), batch, replace=False)][:, None] + offsets
        return observations[index], actions[index]

    def vae_step():
        state["vae"], state["key"], info = update_vae(
            state["vae"], state["key"], *sample(), sizes["SKILL_DIM"]
        )
        jax.block_until_ready((state["vae"], info))

    pieces = {"vae_step": vae_step, "sample": sample}
    for piece in pieces.values():
        for _ in range(3):
            piece()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        command = json.loads(line)
        if command["cmd"] == "quit":
            break
        piece, times = pieces[command.get("what", "vae_step")], []
        for _ in range(command["n"]):
            start = time.perf_counter()
            piece()
            times.append(time.perf_counter() - start)
        print(json.dumps({"times": times}), flush=True)


if __name__ == "__main__":
    main()
