"""supe.py: offline skills then the online high-level agent, end to end on the tiny mazes, and unit tests of the
segment starts, the relabelled transitions, the meta-step, the VAE loss, the KL term and the skill checkpoint."""

import math

import numpy as np
import pytest
import torch
from conftest import (
    SKILL_TINY,
    check_resume_at_an_episode_end,
    import_script,
    only_run,
    read_scalars,
    run_script,
)

import tasks  # noqa: E402  (the repository is on sys.path via conftest)

supe = import_script("supe")
TINY = SKILL_TINY + ["--rm-learning-starts", 150]
EXPECTED = ["offline/recon_loss", "offline/kl_loss", "offline/step_time", "charts/SPS", "charts/episodic_return",
            "charts/episodic_success", "charts/coverage", "eval/success_rate", "eval/episodic_return", "losses/qf_loss",
            "losses/actor_loss", "losses/alpha", "losses/entropy", "losses/rnd_loss", "losses/rm_mask_loss"]  # fmt: skip


def test_runs_end_to_end_and_saves_skills(supe_run):
    scalars = read_scalars(supe_run)
    for tag in EXPECTED:
        assert tag in scalars, tag
    assert all(math.isfinite(value) for values in scalars.values() for _, value in values)
    assert [step for step, _ in scalars["offline/recon_loss"]] == [20, 40, 60]
    assert scalars["eval/success_rate"][0][0] == 0 and scalars["eval/success_rate"][-1][0] == 400
    saved = torch.load(supe_run / "skills.pt", weights_only=True)
    assert (
        "encoder.gru.weight_hh_l0" in saved["skills"]
        and saved["settings"]["skill_dim"] == 8
        and saved["settings"]["skill_horizon"] == 4
    )


def test_skill_checkpoint_skips_pretraining(datasets, supe_run, tmp_path):
    result = run_script("supe.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY,
                        "--skill-checkpoint", supe_run / "skills.pt", cwd=tmp_path)  # fmt: skip
    assert "pretraining skipped" in result.stdout
    scalars = read_scalars(only_run(tmp_path))
    assert "offline/recon_loss" not in scalars and "losses/qf_loss" in scalars


def test_mismatched_skill_checkpoint_is_refused(datasets, supe_run, tmp_path):
    skills = supe_run / "skills.pt"
    cases = [(["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], "--skill-dim", 4], "skill_dim=4"),
             (["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], "--skill-horizon", 2], "skill_horizon=2"),
             (["--env", "pointmaze-umaze-v2", "--dataset-id", datasets["pointmaze_id"]], "another maze")]  # fmt: skip
    for flags, message in cases:
        result = run_script(
            "supe.py", *TINY, *flags, "--skill-checkpoint", skills, cwd=tmp_path, check=False
        )
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        assert message in result.stderr and str(skills) in result.stderr


def test_pretraining_resumes_from_its_checkpoint(datasets, tmp_path):
    args = ["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY, "--total-timesteps", 0,
            "--checkpoint-frequency", 40]  # fmt: skip
    run_script("supe.py", *args, cwd=tmp_path / "full")
    full_dir = only_run(tmp_path / "full")
    checkpoint = torch.load(full_dir / "checkpoint.pt", weights_only=True)
    assert checkpoint["phase"] == "offline" and checkpoint["offline_step"] == 40
    run_script("supe.py", *args, "--resume", full_dir / "checkpoint.pt", cwd=tmp_path / "resumed")
    resumed_dir = only_run(tmp_path / "resumed")
    full, resumed = read_scalars(full_dir), read_scalars(resumed_dir)
    assert [s for s, _ in resumed["offline/recon_loss"]] == [60] and resumed[
        "offline/recon_loss"
    ] == full["offline/recon_loss"][-1:]
    skills = [
        torch.load(d / "skills.pt", weights_only=True)["skills"] for d in (full_dir, resumed_dir)
    ]
    assert all(torch.equal(skills[0][key], skills[1][key]) for key in skills[0])


def test_online_phase_resumes_with_the_same_losses(datasets, supe_run, tmp_path):
    args = ["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY, "--checkpoint-frequency", 200,
            "--skill-checkpoint", supe_run / "skills.pt"]  # fmt: skip
    run_script("supe.py", *args, cwd=tmp_path / "full")
    full_dir = only_run(tmp_path / "full")
    checkpoint = torch.load(full_dir / "checkpoint.pt", weights_only=True)
    assert checkpoint["phase"] == "online" and checkpoint["global_step"] == 200
    run_script("supe.py", *args, "--resume", full_dir / "checkpoint.pt", cwd=tmp_path / "resumed")
    full, resumed = read_scalars(full_dir), read_scalars(only_run(tmp_path / "resumed"))
    for tag in [tag for tag in full if tag.startswith("losses/")]:
        # logged at 200: before the checkpoint
        assert [v for v in full[tag] if v[0] > 200] == resumed[tag], tag


def test_a_resumed_run_logs_what_an_uninterrupted_run_logs(datasets, supe_run, tmp_path):
    args = ["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY, "--skill-checkpoint",
            supe_run / "skills.pt"]  # fmt: skip
    check_resume_at_an_episode_end("supe.py", args, tmp_path)


def test_evaluation_does_not_shift_the_training_rng(datasets, supe_run, tmp_path):
    # evaluation samples the decoder from its own generator: more evaluation episodes, the same training
    args = [
        "--env",
        "antmaze-tiny-v0",
        "--dataset-id",
        datasets["antmaze_id"],
        *TINY,
        "--skill-checkpoint",
        supe_run / "skills.pt",
    ]
    run_script("supe.py", *args, cwd=tmp_path / "one")
    run_script("supe.py", *args, "--eval-episodes", 2, cwd=tmp_path / "two")
    one, two = read_scalars(only_run(tmp_path / "one")), read_scalars(only_run(tmp_path / "two"))
    losses = [tag for tag in one if tag.startswith("losses/")]
    assert losses and all(one[tag] == two[tag] for tag in losses)


def test_bad_horizon_and_the_kl_variant(datasets, supe_run, tmp_path):
    result = run_script(
        "supe.py", "--env", "antmaze-tiny-v0", "--skill-horizon", 3, cwd=tmp_path, check=False
    )
    assert result.returncode == 2 and "does not divide the episode length 100" in result.stderr
    run_script("supe.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY, "--prior-kl-coef", 0.1,
               "--skill-checkpoint", supe_run / "skills.pt", cwd=tmp_path / "kl")  # fmt: skip
    scalars = read_scalars(only_run(tmp_path / "kl"))
    assert all(math.isfinite(v) for _, v in scalars["losses/actor_loss"])


def test_seed_reproducible(datasets, tmp_path):
    for name in ("a", "b"):
        run_script(
            "supe.py",
            "--env",
            "antmaze-tiny-v0",
            "--dataset-id",
            datasets["antmaze_id"],
            *TINY,
            cwd=tmp_path / name,
        )
    first, second = (read_scalars(only_run(tmp_path / name)) for name in ("a", "b"))
    tags = [
        tag for tag in first if tag.startswith(("losses/", "offline/recon", "offline/kl", "eval/"))
    ]
    assert tags and all(first[tag] == second[tag] for tag in tags)


def test_segment_starts_respect_episode_ends():
    ends = np.zeros(12, dtype=bool)
    ends[[4, 11]] = True  # episodes 0..4 and 5..11
    # 1..4 ends exactly at the episode end
    assert supe.segment_starts(ends, 4).tolist() == [0, 1, 5, 6, 7, 8]
    assert supe.segment_starts(ends, 1).tolist() == list(range(12))
    assert supe.segment_starts(ends, 2).tolist() == [0, 1, 2, 3, 5, 6, 7, 8, 9, 10]


def test_pretraining_batches_are_distinct_and_uniform():
    torch.manual_seed(0)
    for n, k in [(10, 10), (10, 9), (1_000_000, 256)]:
        chosen = supe.draw_distinct(n, k)
        assert (
            len(chosen) == k
            and len(chosen.unique()) == k
            and 0 <= chosen.min()
            and chosen.max() < n
        )
    counts = torch.zeros(6)
    for _ in range(6000):  # 3 of 6 items: each is in a subset with probability 1/2
        counts[supe.draw_distinct(6, 3)] += 1
    assert torch.allclose(counts / 6000, torch.full((6,), 0.5), atol=0.03)
    pairs = torch.zeros(6, 6)
    for _ in range(6000):  # and every pair with probability 1/5, as uniform 3-subsets give
        chosen = supe.draw_distinct(6, 3)
        pairs[chosen[:, None], chosen] += 1
    off_diagonal = pairs[~torch.eye(6, dtype=bool)] / 6000
    assert torch.allclose(off_diagonal, torch.full_like(off_diagonal, 0.2), atol=0.03)


def test_pretraining_refuses_data_without_a_segment(capsys):
    args = supe.Args(skill_horizon=4)
    vae = supe.SkillVAE(3, 2, 16, 8, 4)
    with pytest.raises(SystemExit) as exit_info:
        supe.pretrain_skills(
            vae, None, np.zeros(0, dtype=np.int64), args, "unused", torch.device("cpu")
        )
    assert (
        exit_info.value.code == 2
        and "no 4-step segment inside one episode" in capsys.readouterr().err
    )


def tiny_dataset():
    rng = np.random.default_rng(0)
    n, obs_dim = 10, 3
    observations = rng.standard_normal((n, obs_dim)).astype(np.float32)
    next_observations = np.concatenate(
        [observations[1:], rng.standard_normal((1, obs_dim))]
    ).astype(np.float32)
    terminals = np.zeros(n, dtype=bool)
    terminals[6] = True  # an episode that ends at a terminal state at step 6
    ends = terminals.copy()
    ends[-1] = True
    rewards = -np.ones(n, dtype=np.float32)
    rewards[6] = 0.0
    actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    return tasks.Dataset(observations, actions, rewards, terminals, next_observations, ends)


def test_relabelled_transition():
    torch.manual_seed(0)
    dataset, horizon = tiny_dataset(), 4
    vae = supe.SkillVAE(3, 2, 16, 5, horizon)
    starts = supe.segment_starts(dataset.episode_ends, horizon)
    # 4..6 would cross the terminal episode end at 6; 7.. leave the data
    assert starts.tolist() == [0, 1, 2, 3]
    hl = supe.relabel_segments(dataset, starts, vae, horizon, 0.99, "cpu")
    k = list(starts).index(3)  # the segment 3..6 ends in the terminal state
    index = torch.arange(3, 7)
    mean, _ = vae.encoder(
        torch.as_tensor(dataset.observations[index])[None],
        torch.as_tensor(dataset.actions[index])[None],
    )
    np.testing.assert_allclose(
        hl["actions"][k], torch.tanh(mean)[0].clamp(-1 + 1e-5, 1 - 1e-5).detach().numpy(), atol=1e-6
    )
    np.testing.assert_array_equal(hl["observations"][k], dataset.observations[3])
    np.testing.assert_array_equal(hl["next_observations"][k], dataset.next_observations[6])  # s_t+H
    assert hl["rewards"][k] == pytest.approx(-(1 + 0.99 + 0.99**2) + 0.0)
    assert hl["masks"][k] == 0.0 and hl["masks"][0] == 1.0
    assert hl["rewards"][0] == pytest.approx(-(1 + 0.99 + 0.99**2 + 0.99**3))


class ScriptedEnv:
    """Pays the maze's 0/1 reward and terminates at step `goal_at` (0-based), logs the actions it received."""

    def __init__(self, goal_at):
        self.goal_at, self.t, self.actions = goal_at, 0, []

    def step(self, action):
        self.actions.append(action)
        self.t += 1
        reached = self.t - 1 == self.goal_at
        return (
            np.full(4, float(self.t), dtype=np.float32),
            float(reached),
            reached,
            False,
            {"success": reached},
        )


def test_meta_step_discounts_and_stops_at_termination():
    torch.manual_seed(0)
    task = tasks.TASKS["pointmaze-umaze-v2"]
    vae = supe.SkillVAE(4, 2, 16, 3, 4)
    obs, skill = np.zeros(4, dtype=np.float32), torch.zeros(1, 3)
    env = ScriptedEnv(goal_at=99)
    next_obs, reward, terminated, _, _, steps, positions = supe.run_skill(
        env, vae.act, obs, skill, task, 4, 0.99, "cpu"
    )
    assert steps == 4 and len(env.actions) == 4 and next_obs[0] == 4.0 and not terminated
    assert reward == pytest.approx(-(1 + 0.99 + 0.99**2 + 0.99**3))
    assert all(np.abs(a).max() <= 1.0 for a in env.actions)  # decoder samples clipped to [-1, 1]
    env = ScriptedEnv(goal_at=1)
    _, reward, terminated, _, info, steps, positions = supe.run_skill(
        env, vae.act, obs, skill, task, 4, 0.99, "cpu"
    )
    assert steps == 2 and terminated and info["success"] and len(positions) == 2
    assert reward == pytest.approx(-1.0 + 0.99 * 0.0)  # only the executed steps count


def test_vae_loss_terms_and_gradients():
    torch.manual_seed(0)
    vae = supe.SkillVAE(3, 2, 16, 4, 4)
    observations, actions = torch.randn(8, 4, 3), torch.rand(8, 4, 2) * 2 - 1
    torch.manual_seed(1)
    loss, recon, kl = supe.vae_loss(vae, observations, actions, kl_coef=0.1)
    torch.manual_seed(1)
    mean_q, log_var_q = vae.encoder(observations, actions)
    skill = mean_q + (0.5 * log_var_q).exp() * torch.randn_like(mean_q)
    mean_a, log_std_a = vae.decoder(torch.cat([observations, skill[:, None].expand(-1, 4, -1)], -1))
    expected_recon = (
        -torch.distributions.Normal(mean_a, log_std_a.exp()).log_prob(actions).sum(-1).mean()
    )
    posterior = torch.distributions.Normal(mean_q, (0.5 * log_var_q).exp())
    prior_mean, prior_log_std = vae.prior(observations[:, 0])
    expected_kl = torch.distributions.kl_divergence(
        posterior, torch.distributions.Normal(prior_mean, prior_log_std.exp())
    )
    assert recon.item() == pytest.approx(expected_recon.item(), rel=1e-5)
    assert kl.item() == pytest.approx(expected_kl.sum(-1).mean().item(), rel=1e-5)
    assert loss.item() == pytest.approx(recon.item() + 0.1 * kl.item(), rel=1e-5)
    loss.backward()
    # the prior trains through the KL (no stop-gradient)
    assert vae.prior.mean.weight.grad.abs().sum() > 0
    hidden = vae.encoder.gru.bias_hh_l0.shape[0] // 3
    # flax's GRU has no r/z recurrent bias
    assert vae.encoder.gru.bias_hh_l0.grad[: 2 * hidden].abs().sum() == 0


def test_prior_kl_actor_loss():
    torch.manual_seed(0)
    prior = supe.GaussianMLP(3, 4, 16)
    agent = supe.RLPDAgent(3, 4, 16, 2, 0.05)
    obs = torch.randn(6, 3)
    loss, _ = supe.kl_actor_loss_fn(prior, coef=0.5)(
        agent.actor, agent.critic, obs, torch.tensor(0.05)
    )
    mean, log_std = agent.actor(obs)
    prior_mean, prior_log_std = prior(obs)
    kl = torch.distributions.kl_divergence(torch.distributions.Normal(mean, log_std.exp()),
                                           torch.distributions.Normal(prior_mean, prior_log_std.exp())).sum(-1)  # fmt: skip
    # the Q term uses a fresh policy sample, so compare the KL part through a critic that returns zero
    zero_critic = lambda obs, actions: torch.zeros(2, obs.shape[0])  # noqa: E731
    loss, _ = supe.kl_actor_loss_fn(prior, coef=0.5)(
        agent.actor, zero_critic, obs, torch.tensor(0.05)
    )
    assert loss.item() == pytest.approx(0.5 * kl.mean().item(), rel=1e-5)
