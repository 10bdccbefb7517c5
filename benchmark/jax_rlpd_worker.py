"""JAX timing worker of the official SUPE/ExPLORe SACLearner update and its per-step pieces, for benchmark/vs_jax.py.

Written from a description of the official structure, in flax/optax, with the AntMaze preset (obs 29, action 8):
- critic: 10 Q-nets on [obs, action] as one `nn.vmap` over a Dense -> LayerNorm -> ReLU MLP of 3x256 and a Dense(1)
  head, a target copy, REDQ targets from a random subset of NUM_MIN_QS (default 1) target critics drawn without
  replacement per minibatch, discount 0.99, no entropy backup, Polyak tau 0.005 after every critic step;
- actor: a 3x256 ReLU MLP, mean and log-std heads, log-std clipped to [-20, 2], a tanh-squashed Gaussian (the log-prob
  from the pre-tanh sample); temperature: a scalar log-alpha, init alpha 0.05, target entropy -action_dim / 2;
- three optax Adam optimisers at lr 3e-4; flax Dense default init;
- one jitted `update` call: a `jax.lax.scan` over the UTD consecutive minibatches of BATCH rows (each: next actions
  sampled from the actor, the target from the random subset, the MSE over all critics, an Adam step, Polyak), then one
  actor step (alpha * log-prob minus the mean over the critics of Q) and one temperature step on the last minibatch;
- RND: a predictor and a frozen random target, each 3x256 ReLU then Dense(256) on [obs, action]; bonus = 2 * mean of
  the squared difference; its update one Adam step on one transition;
- reward model: a reward regressor and a mask-logit net, each 3x256 ReLU then Dense(1) on [obs, action], an Adam each;
  its update UTD steps (MSE and sigmoid BCE-with-logits) on consecutive slices of the online half, unrolled in one jit;
  the mask is the sigmoid of the mask logit.
It runs in a venv of its own and imports nothing from the repository, nor torch:

    python3 -m venv JAXVENV && JAXVENV/bin/pip install "jax==0.4.30" "jaxlib==0.4.30" "flax==0.10.0" "optax==0.2.3" \
        "numpy==1.26.4"

Protocol (benchmark/vs_jax.py's): started as `python jax_rlpd_worker.py worker scan` with the environment variables UTD,
BATCH, WORKLOAD (`all`: every piece; `update`: only that one) and optionally NUM_MIN_QS; after compiling and warming up
it prints `{"ready": true}`, then answers each stdin line `{"cmd": "time", "n": N, "what": PIECE}` with
`{"times": [seconds per call]}`; `{"cmd": "quit"}` exits. Each timed call draws its rows on the host with numpy (uniform
with replacement from a synthetic buffer of 4 * UTD * BATCH transitions; `sample` acts on one fixed observation),
transfers them, and blocks on the result.
Pieces, the same work as vs_jax.py's torch worker (rows = UTD * BATCH, half = rows / 2):
`update` (one update call on `rows` rows), `rnd_reward` (the RND bonus on both halves of `rows` rows), `rm_mask` (the
reward model's mask on `half` rows, the offline half), `rm_update` (the reward model's UTD steps on `half` rows, the
online half), `rnd_update` (one RND step on one transition), `sample` (one action for one observation).
With END_TO_END=1 (vs_jax.py's `--end-to-end`), also `env_step`: one whole ExPLORe env step, as its loop runs it: an
action from the actor for the env's observation, a step of OGBench's ant (the D4RL ant, 29 / 8; a reset every 1,000
steps), the transition written into the numpy buffer, then every piece above but `sample` once. That needs ogbench
and its mujoco in this venv too: JAXVENV/bin/pip install "ogbench==1.2.2" "mujoco==3.11.0" "dm_control==1.0.44"
"gymnasium==1.4.0" "numpy==1.26.4".

    python benchmark/vs_jax.py --jax-python JAXVENV/bin/python --jax-worker benchmark/jax_rlpd_worker.py --utd 2 20

(vs_jax.py runs this file by default; `--jax-worker` passes another worker of the same protocol.)
"""

import json
import math
import os
import sys
import time
from functools import partial
from typing import NamedTuple

try:
    import flax.linen as nn
    import jax
    import jax.numpy as jnp
except ImportError as missing:  # started by hand, outside the JAX venv
    print(
        f"error: {missing}: benchmark/vs_jax.py runs this worker with the venv of --jax-python",
        file=sys.stderr,
    )
    sys.exit(2)
import numpy as np
import optax
from flax.training.train_state import TrainState

OBS_DIM, ACTION_DIM, HIDDEN, NUM_QS = 29, 8, (256, 256, 256), 10
DISCOUNT, TAU, LEARNING_RATE, INIT_TEMPERATURE = 0.99, 0.005, 3e-4, 0.05
TARGET_ENTROPY = -ACTION_DIM / 2
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
RND_COEF, RND_FEATURES = 2.0, 256  # ExPLORe's coefficient


class MLP(nn.Module):
    """Dense -> [LayerNorm] -> ReLU per width, the last width included."""

    widths: tuple
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x):
        for width in self.widths:
            x = nn.Dense(width)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        return x


class StateActionNet(nn.Module):
    """An MLP on [obs, action] and a linear head; a head of width 1 is squeezed (a Q-value, a reward, a logit)."""

    widths: tuple
    out_dim: int = 1
    layer_norm: bool = False

    @nn.compact
    def __call__(self, observations, actions):
        x = MLP(self.widths, self.layer_norm)(jnp.concatenate([observations, actions], -1))
        out = nn.Dense(self.out_dim)(x)
        return out[..., 0] if self.out_dim == 1 else out


class CriticEnsemble(nn.Module):
    """`members` LayerNorm Q-nets with their own parameters (a leading member axis), the same input: Q [members, B]."""

    members: int

    @nn.compact
    def __call__(self, observations, actions):
        vmapped = nn.vmap(
            StateActionNet,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=self.members,
        )
        return vmapped(HIDDEN, 1, True)(observations, actions)


class Actor(nn.Module):
    """Mean and clipped log-std of the pre-tanh Gaussian."""

    @nn.compact
    def __call__(self, observations):
        x = MLP(HIDDEN)(observations)
        return nn.Dense(ACTION_DIM)(x), jnp.clip(nn.Dense(ACTION_DIM)(x), LOG_STD_MIN, LOG_STD_MAX)


class LogTemperature(nn.Module):
    @nn.compact
    def __call__(self):
        return self.param(
            "log_alpha", lambda _: jnp.asarray(math.log(INIT_TEMPERATURE), jnp.float32)
        )


def squashed_sample(mean, log_std, key):
    """A reparameterised tanh-Gaussian action and its log-prob, the tanh correction as 2 (log 2 - u - softplus(-2u))."""
    noise = jax.random.normal(key, mean.shape)
    pre_tanh = mean + jnp.exp(log_std) * noise
    gaussian = jnp.sum(-0.5 * noise**2 - log_std - 0.5 * math.log(2 * math.pi), -1)
    correction = jnp.sum(2 * (math.log(2.0) - pre_tanh - jax.nn.softplus(-2 * pre_tanh)), -1)
    return jnp.tanh(pre_tanh), gaussian - correction


class Learner(NamedTuple):
    key: jax.Array
    actor: TrainState
    critic: TrainState
    target_params: dict
    temperature: TrainState


def critic_step(learner, minibatch, num_min_qs):
    """One critic step on one minibatch, then the Polyak step of every target critic."""
    key, action_key, subset_key = jax.random.split(learner.key, 3)
    mean, log_std = learner.actor.apply_fn(
        {"params": learner.actor.params}, minibatch["next_observations"]
    )
    # no entropy backup: the log-prob is unused
    next_actions, _ = squashed_sample(mean, log_std, action_key)
    subset = jax.random.choice(subset_key, NUM_QS, (num_min_qs,), replace=False)
    subset_params = jax.tree_util.tree_map(lambda leaf: leaf[subset], learner.target_params)
    next_q = CriticEnsemble(num_min_qs).apply(
        {"params": subset_params}, minibatch["next_observations"], next_actions
    )
    target_q = minibatch["rewards"] + DISCOUNT * minibatch["masks"] * next_q.min(0)

    def loss_fn(params):
        q = learner.critic.apply_fn(
            {"params": params}, minibatch["observations"], minibatch["actions"]
        )
        return jnp.mean((q - target_q) ** 2), q.mean()

    grads, q_mean = jax.grad(loss_fn, has_aux=True)(learner.critic.params)
    critic = learner.critic.apply_gradients(grads=grads)
    target_params = jax.tree_util.tree_map(
        lambda new, old: TAU * new + (1 - TAU) * old, critic.params, learner.target_params
    )
    return learner._replace(key=key, critic=critic, target_params=target_params), q_mean


def actor_step(learner, minibatch):
    key, action_key = jax.random.split(learner.key)
    alpha = jnp.exp(learner.temperature.apply_fn({"params": learner.temperature.params}))

    def loss_fn(params):
        mean, log_std = learner.actor.apply_fn({"params": params}, minibatch["observations"])
        actions, log_probs = squashed_sample(mean, log_std, action_key)
        q = learner.critic.apply_fn(
            {"params": learner.critic.params}, minibatch["observations"], actions
        ).mean(0)
        return jnp.mean(alpha * log_probs - q), -log_probs.mean()

    grads, entropy = jax.grad(loss_fn, has_aux=True)(learner.actor.params)
    return learner._replace(key=key, actor=learner.actor.apply_gradients(grads=grads)), entropy


def temperature_step(learner, entropy):
    def loss_fn(params):  # the gradient with respect to log-alpha
        return jnp.exp(learner.temperature.apply_fn({"params": params})) * (
            entropy - TARGET_ENTROPY
        )

    grads = jax.grad(loss_fn)(learner.temperature.params)
    return learner._replace(temperature=learner.temperature.apply_gradients(grads=grads))


@partial(jax.jit, static_argnames=("utd", "num_min_qs"))
def update(learner, batch, utd, num_min_qs):
    """One update call: UTD critic steps under `lax.scan` over consecutive minibatches, one actor and one temperature
    step on the last minibatch."""
    minibatches = jax.tree_util.tree_map(
        lambda x: x.reshape(utd, x.shape[0] // utd, *x.shape[1:]), batch
    )
    learner, q_means = jax.lax.scan(
        lambda carry, mb: critic_step(carry, mb, num_min_qs), learner, minibatches
    )
    learner, entropy = actor_step(learner, jax.tree_util.tree_map(lambda x: x[-1], minibatches))
    return temperature_step(learner, entropy), {"q": q_means[-1], "entropy": entropy}


@partial(jax.jit, static_argnames="apply_fn")
def sample_action(apply_fn, params, key, observation):
    """One action for the env: only the actor's parameters and the key go in, the new key comes back."""
    key, action_key = jax.random.split(key)
    mean, log_std = apply_fn({"params": params}, observation)
    return squashed_sample(mean, log_std, action_key)[0], key


class RND(NamedTuple):
    predictor: TrainState
    target_params: dict


@jax.jit
def rnd_bonus(rnd, observations, actions):
    features = rnd.predictor.apply_fn({"params": rnd.predictor.params}, observations, actions)
    targets = rnd.predictor.apply_fn({"params": rnd.target_params}, observations, actions)
    return RND_COEF * jnp.mean((features - targets) ** 2, -1)


@jax.jit
def rnd_update(rnd, observations, actions):
    targets = rnd.predictor.apply_fn({"params": rnd.target_params}, observations, actions)

    def loss_fn(params):
        return jnp.mean(
            (rnd.predictor.apply_fn({"params": params}, observations, actions) - targets) ** 2
        )

    return rnd._replace(
        predictor=rnd.predictor.apply_gradients(grads=jax.grad(loss_fn)(rnd.predictor.params))
    )


class RewardModel(NamedTuple):
    reward: TrainState
    mask: TrainState


@jax.jit
def rm_mask(model, observations, actions):
    return jax.nn.sigmoid(model.mask.apply_fn({"params": model.mask.params}, observations, actions))


@partial(jax.jit, static_argnames="utd")
def rm_update(model, batch, utd):
    """UTD steps on consecutive slices of the online rows, each an Adam step of both nets (a Python loop, unrolled)."""
    size = batch["rewards"].shape[0] // utd
    for i in range(utd):
        rows = {name: x[i * size : (i + 1) * size] for name, x in batch.items()}

        def reward_loss(params):
            prediction = model.reward.apply_fn(
                {"params": params}, rows["observations"], rows["actions"]
            )
            return jnp.mean((prediction - rows["rewards"]) ** 2)

        def mask_loss(params):
            logits = model.mask.apply_fn({"params": params}, rows["observations"], rows["actions"])
            return optax.sigmoid_binary_cross_entropy(logits, rows["masks"]).mean()

        model = RewardModel(
            model.reward.apply_gradients(grads=jax.grad(reward_loss)(model.reward.params)),
            model.mask.apply_gradients(grads=jax.grad(mask_loss)(model.mask.params)),
        )
    return model


def train_state(module, key, *inputs):
    return TrainState.create(
        apply_fn=module.apply,
        params=module.init(key, *inputs)["params"],
        tx=optax.adam(LEARNING_RATE),
    )


def refuse(message):
    """One line and exit code 2, as the repository's scripts do."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def main():
    if sys.argv[1:] != ["worker", "scan"]:
        refuse(
            "usage: python jax_rlpd_worker.py worker scan (sizes from UTD, BATCH, WORKLOAD, NUM_MIN_QS)"
        )
    try:
        utd, batch_size = int(os.environ.get("UTD", 20)), int(os.environ.get("BATCH", 256))
        num_min_qs = int(os.environ.get("NUM_MIN_QS", 1))
    except ValueError as error:
        refuse(f"UTD, BATCH and NUM_MIN_QS must be integers ({error})")
    workload = os.environ.get("WORKLOAD", "all")
    if utd < 1 or batch_size < 2 or batch_size % 2 or not 1 <= num_min_qs <= NUM_QS:
        refuse(f"UTD must be >= 1, BATCH even and >= 2, NUM_MIN_QS 1-{NUM_QS}")
    if workload not in ("all", "update"):
        refuse(f"WORKLOAD must be all or update, not {workload!r}")
    rows = utd * batch_size
    half = rows // 2

    # the synthetic buffer, drawn uniformly with replacement as the torch worker's
    rng = np.random.default_rng(0)
    capacity = 4 * rows
    buffer = {
        "observations": rng.standard_normal((capacity, OBS_DIM), dtype=np.float32),
        "actions": rng.uniform(-1, 1, (capacity, ACTION_DIM)).astype(np.float32),
        "rewards": -np.ones(capacity, np.float32),
        "masks": np.ones(capacity, np.float32),
        "next_observations": rng.standard_normal((capacity, OBS_DIM), dtype=np.float32),
    }

    def draw(count):
        index = rng.integers(0, capacity, count)
        return {name: x[index] for name, x in buffer.items()}

    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    obs, action = jnp.zeros((1, OBS_DIM)), jnp.zeros((1, ACTION_DIM))
    critic = train_state(CriticEnsemble(NUM_QS), keys[1], obs, action)
    actor, temperature = train_state(Actor(), keys[2], obs), train_state(LogTemperature(), keys[3])
    # the target starts equal to the critic
    learner = Learner(keys[0], actor, critic, critic.params, temperature)
    rnd_net = StateActionNet(HIDDEN, RND_FEATURES)
    rnd = RND(
        train_state(rnd_net, keys[4], obs, action), rnd_net.init(keys[5], obs, action)["params"]
    )
    rm_net = StateActionNet(HIDDEN)
    model = RewardModel(
        train_state(rm_net, keys[6], obs, action), train_state(rm_net, keys[7], obs, action)
    )
    state = {"learner": learner, "rnd": rnd, "model": model, "key": jax.random.PRNGKey(1)}
    one_observation = rng.standard_normal((1, OBS_DIM), dtype=np.float32)

    def time_update():
        state["learner"], info = update(state["learner"], draw(rows), utd, num_min_qs)
        jax.block_until_ready((state["learner"], info))

    def time_rnd_reward():
        batch = draw(rows)
        online = rnd_bonus(state["rnd"], batch["observations"][:half], batch["actions"][:half])
        offline = rnd_bonus(state["rnd"], batch["observations"][half:], batch["actions"][half:])
        jax.block_until_ready((online, offline))

    def time_rm_mask():
        batch = draw(half)
        jax.block_until_ready(rm_mask(state["model"], batch["observations"], batch["actions"]))

    def time_rm_update():
        state["model"] = rm_update(state["model"], draw(half), utd)
        jax.block_until_ready(state["model"])

    def time_rnd_update():
        batch = draw(1)
        state["rnd"] = rnd_update(state["rnd"], batch["observations"], batch["actions"])
        jax.block_until_ready(state["rnd"])

    def time_sample():
        actor = state["learner"].actor
        action, state["key"] = sample_action(
            actor.apply_fn, actor.params, state["key"], one_observation
        )
        np.asarray(action)

    pieces = dict(
        update=time_update,
        rnd_reward=time_rnd_reward,
        rm_mask=time_rm_mask,
        rm_update=time_rm_update,
    )
    pieces.update(rnd_update=time_rnd_update, sample=time_sample)
    if os.environ.get("END_TO_END") == "1":
        try:
            from ogbench.locomaze.ant import AntEnv
        except ImportError as missing:
            refuse(f"{missing}: END_TO_END=1 steps OGBench's ant; install ogbench in this venv")

        env = AntEnv(render_mode=None)
        live = {"obs": env.reset(seed=0)[0], "step": 0, "index": 0}

        def time_env_step():
            observation = live["obs"].astype(np.float32)[None]
            actor = state["learner"].actor
            action, state["key"] = sample_action(
                actor.apply_fn, actor.params, state["key"], observation
            )
            action = np.asarray(action)[0]
            next_observation, reward, terminated, truncated, _ = env.step(action)
            index = live["index"] % capacity  # the newest transition overwrites the oldest
            transition = dict(observations=observation[0], actions=action, rewards=reward - 1.0)
            transition.update(masks=1.0 - terminated, next_observations=next_observation)
            for name, value in transition.items():
                buffer[name][index] = value
            live.update(obs=next_observation, step=live["step"] + 1, index=live["index"] + 1)
            if terminated or live["step"] == 1000:
                live.update(obs=env.reset()[0], step=0)
            for piece in (
                time_rnd_reward,
                time_rm_mask,
                time_update,
                time_rm_update,
                time_rnd_update,
            ):
                piece()

        pieces["env_step"] = time_env_step
    if workload == "update":
        pieces = {"update": time_update}
    for piece in pieces.values():
        for _ in range(3):
            piece()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        command = json.loads(line)
        if command["cmd"] == "quit":
            break
        piece, times = pieces[command.get("what", "update")], []
        for _ in range(command["n"]):
            start = time.perf_counter()
            piece()
            times.append(time.perf_counter() - start)
        print(json.dumps({"times": times}), flush=True)


if __name__ == "__main__":
    main()
