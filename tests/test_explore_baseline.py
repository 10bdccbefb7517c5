"""explore_baseline.py: end to end on the tiny mazes (the update path runs), and unit tests of the parts that can be
silently wrong (batch composition, UTD schedule, target critics, relabelling, log-probs, resume, reproducibility)."""

import copy
import math
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from conftest import TIMING_TAGS, explore, only_run, read_scalars, resume_in_place, run_script

TINY = [
    "--total-timesteps",
    300,
    "--learning-starts",
    100,
    "--batch-size",
    32,
    "--hidden-dim",
    32,
    "--utd-ratio",
    2,
    "--num-qs",
    4,
    "--eval-frequency",
    200,
    "--eval-episodes",
    1,
    "--rnd-learning-starts",
    150,
    "--rm-learning-starts",
    150,
]
EXPECTED = [
    "charts/SPS",
    "charts/episodic_return",
    "charts/episodic_length",
    "charts/episodic_success",
    "charts/coverage",
    "eval/episodic_return",
    "eval/episodic_length",
    "eval/success_rate",
    "losses/qf_loss",
    "losses/q_values",
    "losses/actor_loss",
    "losses/alpha",
    "losses/alpha_loss",
    "losses/entropy",
    "losses/rnd_loss",
    "losses/rm_reward_loss",
    "losses/rm_mask_loss",
]


def explore_tiny(datasets, *extra, cwd, check=True):
    """explore_baseline.py on the tiny antmaze with its random dataset and the tiny settings."""
    return run_script("explore_baseline.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY, *extra,
                      cwd=cwd, check=check)  # fmt: skip


def losses_of(run_dir):
    return {
        tag: values for tag, values in read_scalars(run_dir).items() if tag.startswith("losses/")
    }


def test_runs_end_to_end(datasets, tmp_path):
    explore_tiny(datasets, "--save-model", cwd=tmp_path)
    run_dir = only_run(tmp_path)
    scalars = read_scalars(run_dir)
    for tag in EXPECTED:
        assert tag in scalars, tag
    assert all(math.isfinite(value) for values in scalars.values() for _, value in values)
    # at step 0, every 200, and at the end
    assert [step for step, _ in scalars["eval/success_rate"]] == [0, 200, 300]
    # logged every 100 steps once the updates started at step 100
    assert len(scalars["losses/qf_loss"]) == 2
    # plain tensors and primitives only
    saved = torch.load(run_dir / "explore_baseline.pt", weights_only=True)
    assert saved["args"]["env_id"] == "antmaze-tiny-v0" and "actor.mean.weight" in saved["agent"]


def test_online_baseline_and_d4rl_file(datasets, tmp_path):
    # the "Online" row of the paper needs no dataset at all
    run_script("explore_baseline.py", "--env", "pointmaze-tiny-v0", "--offline-ratio", 0, "--no-rnd-offline", *TINY,
               cwd=tmp_path / "online")  # fmt: skip
    assert "losses/qf_loss" in read_scalars(only_run(tmp_path / "online"))
    run_script("explore_baseline.py", "--env", "antmaze-tiny-v0", "--dataset-path", datasets["hdf5"], "--offline-relabel-type",
               "gt", *TINY, cwd=tmp_path / "hdf5")  # fmt: skip
    assert "losses/qf_loss" in read_scalars(only_run(tmp_path / "hdf5"))


def test_seed_reproducible(datasets, tmp_path):
    for name in ("a", "b"):
        explore_tiny(datasets, cwd=tmp_path / name)
    first, second = losses_of(only_run(tmp_path / "a")), losses_of(only_run(tmp_path / "b"))
    assert first and first == second
    explore_tiny(datasets, "--seed", 2, cwd=tmp_path / "c")
    assert losses_of(only_run(tmp_path / "c")) != first


def test_resume_gives_the_same_losses(datasets, tmp_path):
    args = [
        "--env",
        "antmaze-tiny-v0",
        "--dataset-id",
        datasets["antmaze_id"],
        *TINY,
        "--total-timesteps",
        500,
        "--checkpoint-frequency",
        250,
    ]
    run_script("explore_baseline.py", *args, cwd=tmp_path / "full")
    full_dir = only_run(tmp_path / "full")
    checkpoint = tmp_path / "checkpoint.pt"
    shutil.copy(full_dir / "checkpoint.pt", checkpoint)
    resumed_at = torch.load(checkpoint, weights_only=True)["global_step"]
    assert resumed_at == 300  # the first episode start (every 100 steps) at or after step 250
    # a killed run restarts from its checkpoint in a fresh process (here in another folder, to keep both logs)
    run_script("explore_baseline.py", *args, "--resume", checkpoint, cwd=tmp_path / "resumed")
    resumed_dir = only_run(tmp_path / "resumed")
    assert resumed_dir.name == full_dir.name
    full, resumed = losses_of(full_dir), losses_of(resumed_dir)
    assert set(full) == set(resumed)
    for tag, values in full.items():
        # step 300 came before the checkpoint
        after = [(step, value) for step, value in values if step > resumed_at]
        assert after and after == resumed[tag], tag
    # and resumed in its own folder, as the sweep runner does: the event files read as those of the uninterrupted run
    uninterrupted = {
        tag: values for tag, values in read_scalars(full_dir).items() if tag not in TIMING_TAGS
    }
    assert (
        resume_in_place("explore_baseline.py", args, full_dir, tmp_path / "in_place")
        == uninterrupted
    )


def test_mismatched_checkpoint_is_refused(datasets, tmp_path):
    args = [
        "--env",
        "antmaze-tiny-v0",
        "--dataset-id",
        datasets["antmaze_id"],
        *TINY,
        "--checkpoint-frequency",
        100,
    ]
    run_script("explore_baseline.py", *args, cwd=tmp_path)
    checkpoint = only_run(tmp_path) / "checkpoint.pt"
    result = run_script(
        "explore_baseline.py",
        *args,
        "--hidden-dim",
        64,
        "--resume",
        checkpoint,
        cwd=tmp_path,
        check=False,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "hidden_dim 32 (this run: 64)" in result.stderr


def test_nonfinite_loss_stops_with_a_checkpoint(datasets, tmp_path):
    result = explore_tiny(datasets, "--q-lr", 1e25, cwd=tmp_path, check=False)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "losses/" in result.stderr and "at env step 200" in result.stderr
    assert (only_run(tmp_path) / "checkpoint_nonfinite.pt").exists()


def test_first_goal_env_step_is_the_first_successful_episode(tmp_path):
    # random actions reach the goal of the short point corridor now and then
    run_script("explore_baseline.py", "--env", "pointmaze-tiny-v0", "--offline-ratio", 0, "--no-rnd-offline", *TINY,
               "--total-timesteps", 1000, "--learning-starts", 1000, cwd=tmp_path)  # fmt: skip
    scalars = read_scalars(only_run(tmp_path))
    first_success = next(step for step, value in scalars["charts/episodic_success"] if value == 1.0)
    # logged at the env steps taken
    assert scalars["charts/first_goal_env_step"] == [(first_success, float(first_success))]


def test_offline_ratio_bounds(datasets, tmp_path):
    result = run_script(
        "explore_baseline.py",
        "--env",
        "antmaze-tiny-v0",
        "--offline-ratio",
        1.5,
        cwd=tmp_path,
        check=False,
    )
    assert (
        result.returncode == 2
        and "--offline-ratio 1.5 is outside [0, 1]" in result.stderr
        and "Traceback" not in result.stderr
    )
    # all-offline minibatches: nothing online to train the reward model on, and the run stays finite
    explore_tiny(datasets, "--offline-ratio", 1.0, cwd=tmp_path / "all_offline")
    scalars = read_scalars(only_run(tmp_path / "all_offline"))
    assert "losses/qf_loss" in scalars and "losses/rm_mask_loss" not in scalars
    assert all(math.isfinite(value) for values in scalars.values() for _, value in values)


def fake_batch(rows, obs_dim=5, action_dim=3, reward=0.0):
    return explore.Batch(
        torch.randn(rows, obs_dim),
        torch.rand(rows, action_dim) * 2 - 1,
        torch.full((rows,), reward),
        torch.ones(rows),
        torch.randn(rows, obs_dim),
    )


@pytest.mark.parametrize("offline_ratio", [0.5, 0.25])
def test_every_minibatch_has_the_offline_share(offline_ratio):
    utd, size = 5, 16
    offline_rows = round(size * offline_ratio)
    batch = explore.interleave(
        fake_batch(utd * offline_rows, reward=1.0), fake_batch(utd * (size - offline_rows)), utd
    )
    assert batch.rewards.shape == (utd * size,)
    for i in range(utd):
        assert batch.rewards[i * size : (i + 1) * size].sum() == offline_rows
    assert explore.interleave(None, fake_batch(utd * size), utd).rewards.shape == (utd * size,)


class Settings:
    batch_size = 8
    utd_ratio = 3
    num_qs = 4
    num_min_qs = 1
    gamma = 0.99
    tau = 0.005
    backup_entropy = False
    target_entropy = -1.5
    policy_lr = q_lr = alpha_lr = 3e-4


def test_the_default_matmul_precision_is_float32_on_cpu_and_bf16_is_not():
    """--matmul-precision tf32 (the default) means TF32 on NVIDIA GPUs only: a CPU update must be bitwise that of
    float32, as the JAX reference computes there. bf16 must change it where the CPU has bfloat16 support, which
    shows the comparison can see a change."""

    class PaperBatch(Settings):
        batch_size = 256

    cpu, before, updated = torch.device("cpu"), torch.get_float32_matmul_precision(), {}
    try:
        for setting in ("float32", "tf32", "bf16"):
            explore.set_matmul_precision(setting, cpu)
            torch.manual_seed(0)
            agent = explore.RLPDAgent(29, 8, 256, Settings.num_qs, 0.05)
            batch = fake_batch(PaperBatch.utd_ratio * PaperBatch.batch_size, 29, 8)
            explore.rlpd_update(agent, agent.make_optimizers(PaperBatch), batch, PaperBatch)
            updated[setting] = [p.detach().clone() for p in agent.parameters()]
    finally:
        torch.set_float32_matmul_precision(before)
    assert all(torch.equal(a, b) for a, b in zip(updated["float32"], updated["tf32"]))
    if torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported():
        assert not all(torch.equal(a, b) for a, b in zip(updated["float32"], updated["bf16"]))


def test_utd_schedule_steps_critic_utd_times_and_actor_once():
    torch.manual_seed(0)
    agent = explore.RLPDAgent(5, 3, 16, Settings.num_qs, 0.05)
    optimizers = agent.make_optimizers(Settings)
    target_before = [p.clone() for p in agent.critic_target.parameters()]
    losses = explore.rlpd_update(
        agent, optimizers, fake_batch(Settings.utd_ratio * Settings.batch_size), Settings
    )
    steps = {name: int(next(iter(opt.state.values()))["step"]) for name, opt in optimizers.items()}
    assert steps == {"critic": 3, "actor": 1, "alpha": 1}
    assert set(losses) == {"qf_loss", "q_values", "actor_loss", "alpha_loss", "entropy", "alpha"}
    # three Polyak steps moved every target weight towards the critic, and never all the way
    for before, target, online in zip(
        target_before, agent.critic_target.parameters(), agent.critic.parameters()
    ):
        assert not torch.equal(before, target) or torch.equal(before, online)
        # tau < 1: never all the way
        assert not torch.equal(target, online) or torch.equal(before, online)
    assert agent.log_alpha.exp().item() != pytest.approx(0.05, abs=0)


def test_target_uses_only_the_chosen_target_critics():
    torch.manual_seed(0)
    agent = explore.RLPDAgent(5, 3, 16, 4, 0.1)
    # a target that differs from the critic, as it does after training
    agent.critic_target.load_state_dict(explore.VectorizedQNetwork(5, 3, 16, 4).state_dict())
    critic, target = agent.critic, agent.critic_target
    batch, next_actions = fake_batch(8, reward=-1.0), torch.rand(8, 3) * 2 - 1
    all_next_q = target(batch.next_observations, next_actions).detach()
    for members in ([2], [0, 3]):
        subset = target(batch.next_observations, next_actions, torch.tensor(members)).detach()
        np.testing.assert_allclose(subset, all_next_q[members], rtol=1e-5, atol=1e-6)
        q = critic(batch.observations, batch.actions).detach()
        expected = ((q - (-1.0 + 0.99 * all_next_q[members].min(0).values)) ** 2).mean()
        loss, _ = explore.critic_loss_fn(
            agent,
            batch,
            next_actions,
            torch.zeros(8),
            torch.tensor(members),
            torch.tensor(0.1),
            Settings,
        )
        assert loss.item() == pytest.approx(expected.item(), rel=1e-5)
    # masks stop the bootstrap
    terminal = batch._replace(masks=torch.zeros(8))
    loss, _ = explore.critic_loss_fn(
        agent,
        terminal,
        next_actions,
        torch.zeros(8),
        torch.tensor([1]),
        torch.tensor(0.1),
        Settings,
    )
    assert loss.item() == pytest.approx(
        ((critic(batch.observations, batch.actions).detach() + 1.0) ** 2).mean().item(), rel=1e-5
    )


def test_target_critic_choice_is_random_per_minibatch():
    torch.manual_seed(0)
    chosen = []

    def recording_critic_loss(agent, batch, next_actions, next_log_probs, members, *rest):
        chosen.append(tuple(members.tolist()))
        return explore.critic_loss_fn(agent, batch, next_actions, next_log_probs, members, *rest)

    settings = type("S", (Settings,), {"num_qs": 10, "num_min_qs": 2, "utd_ratio": 8})
    agent = explore.RLPDAgent(5, 3, 16, 10, 0.05)
    batch = fake_batch(settings.utd_ratio * settings.batch_size)
    for _ in range(3):
        explore.rlpd_update(
            agent,
            agent.make_optimizers(settings),
            batch,
            settings,
            (recording_critic_loss, explore.actor_loss_fn),
        )
    # 2 distinct critics, every minibatch
    assert len(chosen) == 24 and all(len(set(members)) == 2 for members in chosen)
    assert len(set(chosen)) > 10  # drawn anew for every minibatch


def test_batched_ensemble_equals_a_loop_of_modules():
    torch.manual_seed(0)
    ensemble = explore.VectorizedQNetwork(5, 3, 16, 4)
    loop = [
        torch.nn.Sequential(
            torch.nn.Linear(8, 16),
            torch.nn.LayerNorm(16, eps=1e-6),
            torch.nn.ReLU(),
            torch.nn.Linear(16, 16),
            torch.nn.LayerNorm(16, eps=1e-6),
            torch.nn.ReLU(),
            torch.nn.Linear(16, 16),
            torch.nn.LayerNorm(16, eps=1e-6),
            torch.nn.ReLU(),
            torch.nn.Linear(16, 1),
        )
        for _ in range(4)
    ]
    net = ensemble.net
    with torch.no_grad():
        for e, module in enumerate(loop):
            linears = [m for m in module if isinstance(m, torch.nn.Linear)]
            norms = [m for m in module if isinstance(m, torch.nn.LayerNorm)]
            for linear, layer in zip(linears, list(net.hidden) + [net.out]):
                linear.weight.copy_(layer.weight[e].T), linear.bias.copy_(layer.bias[e, 0])
            for norm, scale, bias in zip(norms, net.norm_scales, net.norm_biases):
                norm.weight.copy_(scale[e, 0] + 0.1 * e), norm.bias.copy_(bias[e, 0] - 0.1)
                scale[e, 0] += 0.1 * e
                bias[e, 0] -= 0.1
    batch = fake_batch(8)
    q_batched = ensemble(batch.observations, batch.actions)
    q_loop = torch.stack(
        [m(torch.cat([batch.observations, batch.actions], -1)).squeeze(-1) for m in loop]
    )
    torch.testing.assert_close(q_batched, q_loop)
    target = torch.randn(8)
    ((q_batched - target) ** 2).mean().backward()
    sum(((q - target) ** 2).mean() for q in q_loop).div(4).backward()
    torch.testing.assert_close(net.hidden[0].weight.grad[2], loop[2][0].weight.grad.T)


def test_flax_initialisation():
    torch.manual_seed(0)
    layer = explore.EnsembleLinear(3, 200, 100)
    bound = (6 / 300) ** 0.5
    assert (
        layer.weight.abs().max() <= bound
        and layer.weight.abs().max() > 0.95 * bound
        and layer.bias.abs().sum() == 0
    )


def test_tanh_gaussian_log_prob():
    torch.manual_seed(0)
    actor = explore.Actor(5, 3, 16)
    obs = torch.randn(64, 5)
    generator = torch.Generator().manual_seed(1)
    action, log_prob = actor.sample(obs, generator)
    mean, log_std = actor(obs)
    noise = torch.randn(mean.shape, generator=torch.Generator().manual_seed(1))
    pre_tanh = mean + log_std.exp() * noise
    distribution = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.exp()), torch.distributions.TanhTransform()
    )
    torch.testing.assert_close(action, torch.tanh(pre_tanh))
    reference = torch.distributions.Normal(mean, log_std.exp()).log_prob(pre_tanh).sum(
        -1
    ) - torch.log1p(-(torch.tanh(pre_tanh) ** 2)).sum(-1)
    torch.testing.assert_close(log_prob, reference, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(
        log_prob, distribution.log_prob(action).sum(-1), rtol=1e-3, atol=1e-3
    )
    assert torch.equal(actor.deterministic(obs), torch.tanh(mean))


def test_offline_labels():
    torch.manual_seed(0)
    reward_model, rnd = explore.RewardModel(5, 3, 16), explore.RND(5, 3, 16, coef=2.0)
    offline = fake_batch(10, reward=7.0)._replace(masks=torch.full((10,), 0.5))
    predicted_reward, predicted_mask = reward_model.predict(offline.observations, offline.actions)
    bonus = rnd.bonus(offline.observations, offline.actions)
    assert (bonus > 0).all()

    def settings(relabel_type, rnd_offline):
        return SimpleNamespace(offline_relabel_type=relabel_type, rnd_offline=rnd_offline)

    minimum = explore.label_offline_batch(offline, settings("min", True), -1.0, reward_model, rnd)
    torch.testing.assert_close(minimum.rewards, -1.0 + bonus)
    torch.testing.assert_close(minimum.masks, predicted_mask)  # from the RM, never from the data
    assert ((predicted_mask > 0) & (predicted_mask < 1)).all()
    predicted = explore.label_offline_batch(
        offline, settings("pred", False), -1.0, reward_model, rnd
    )
    torch.testing.assert_close(predicted.rewards, predicted_reward)
    ground_truth = explore.label_offline_batch(
        offline, settings("gt", False), -1.0, reward_model, rnd
    )
    assert (ground_truth.rewards == 7.0).all() and (ground_truth.masks == 0.5).all()
    torch.testing.assert_close(minimum.observations, offline.observations)


def test_rnd_bonus_and_update():
    torch.manual_seed(0)
    rnd = explore.RND(5, 3, 32, coef=8.0)
    obs, action = torch.randn(1, 5), torch.rand(1, 3)
    torch.testing.assert_close(rnd.bonus(obs, action), 8.0 * rnd.error(obs, action).detach())
    optimizer = torch.optim.Adam(rnd.predictor.parameters(), lr=1e-3)
    before, other_before = rnd.bonus(obs, action), rnd.bonus(-obs, action)
    for _ in range(50):
        loss = rnd.error(obs, action).mean()
        optimizer.zero_grad(), loss.backward(), optimizer.step()
    assert rnd.bonus(obs, action) < 0.2 * before  # the trained transition is no longer novel
    assert all(not p.requires_grad for p in rnd.target.parameters())
    assert rnd.bonus(-obs, action) > rnd.bonus(obs, action) and other_before > 0


def test_reward_model_learns_rewards_and_masks():
    torch.manual_seed(0)
    reward_model = explore.RewardModel(5, 3, 32)
    optimizer = torch.optim.Adam(reward_model.parameters(), lr=1e-3)
    online = fake_batch(200)
    online = online._replace(
        rewards=online.observations[:, 0], masks=(online.observations[:, 1] > 0).float()
    )
    first = explore.update_reward_model(reward_model, optimizer, online, 20)
    for _ in range(30):
        last = explore.update_reward_model(reward_model, optimizer, online, 20)
    assert last[0] < 0.5 * first[0] and last[1] < 0.7 * first[1]


def test_batched_update_gives_the_loop_of_modules_losses():
    # the same update call on the same inputs and RNG stream, with the naive critics of benchmark/update_speed.py
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location(
        "update_speed", REPO / "benchmark" / "update_speed.py"
    )
    update_speed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(update_speed)
    torch.manual_seed(0)
    agent = explore.RLPDAgent(5, 3, 16, Settings.num_qs, 0.05)
    loop, loop_optimizers = update_speed.loop_agent_from(agent, fused=True)
    optimizers = agent.make_optimizers(Settings)
    for call in range(2):
        batch = fake_batch(Settings.utd_ratio * Settings.batch_size)
        torch.manual_seed(call)
        batched_losses = explore.rlpd_update(agent, optimizers, batch, Settings)
        torch.manual_seed(call)
        loop_losses = explore.rlpd_update(loop, loop_optimizers, batch, Settings)
        for name, value in batched_losses.items():
            assert value.item() == pytest.approx(loop_losses[name].item(), rel=1e-4, abs=1e-6), name
    batch = fake_batch(8)
    torch.testing.assert_close(
        agent.critic(batch.observations, batch.actions),
        loop.critic(batch.observations, batch.actions),
        rtol=1e-4,
        atol=1e-5,
    )


def test_compiled_runs_are_reproducible(datasets, tmp_path):
    runs = []
    for name in ("first", "second"):
        (tmp_path / name).mkdir()
        result = explore_tiny(datasets, "--compile", "yes", cwd=tmp_path / name)
        assert "the losses compile at the first update" in result.stdout
        scalars = read_scalars(only_run(tmp_path / name))
        runs.append({tag: values for tag, values in scalars.items() if tag not in TIMING_TAGS})
    assert len(runs[0]["losses/qf_loss"]) == 2 and all(
        math.isfinite(v) for _, v in runs[0]["losses/qf_loss"]
    )
    assert runs[0] == runs[1]


def test_compiled_updates_compute_what_eager_updates_do():
    """Ten update calls from the same start with the same random numbers (Inductor's fallback_random draws them as
    eager does): the compiled losses must give the eager losses and weights, up to float rounding."""
    torch.manual_seed(0)
    start = explore.RLPDAgent(5, 3, 16, Settings.num_qs, 0.05)
    batches = [fake_batch(Settings.utd_ratio * Settings.batch_size) for _ in range(10)]
    trained = {}
    with torch._inductor.config.patch(fallback_random=True):
        for setting in ("no", "yes"):
            agent = copy.deepcopy(start)
            optimizers, loss_fns = (
                agent.make_optimizers(Settings),
                explore.compile_loss_fns(setting, 0),
            )
            torch.manual_seed(1)
            losses = [
                explore.rlpd_update(agent, optimizers, batch, Settings, loss_fns)
                for batch in batches
            ]
            trained[setting] = (
                agent,
                [
                    value
                    for out in losses
                    for value in (out["qf_loss"].item(), out["actor_loss"].item())
                ],
            )
    (eager, eager_losses), (compiled, compiled_losses) = trained["no"], trained["yes"]
    assert compiled_losses == pytest.approx(eager_losses, rel=1e-4, abs=1e-5)
    for mine, theirs in zip(compiled.state_dict().values(), eager.state_dict().values()):
        assert torch.allclose(mine, theirs, rtol=1e-3, atol=1e-4)


def test_auto_compiles_only_runs_long_enough_to_repay_it():
    assert explore.compile_loss_fns("auto", 9_999) == (
        explore.critic_loss_fn,
        explore.actor_loss_fn,
    )
    assert explore.compile_loss_fns("no", 10**6) == (explore.critic_loss_fn, explore.actor_loss_fn)
    for setting, calls in [("auto", 10_000), ("yes", 1)]:
        critic_loss, actor_loss = explore.compile_loss_fns(setting, calls)
        assert critic_loss is not explore.critic_loss_fn and actor_loss is not explore.actor_loss_fn
