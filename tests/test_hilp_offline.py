"""hilp_offline.py: HILP pretraining then the online high-level agent, end to end on the tiny maze, and unit tests of
the goal sampler, the value-loss conventions, the skill reward, the relabelled direction and the zero-vector guard."""

import math

import numpy as np
import pytest
import torch
from conftest import (
    check_resume_at_an_episode_end,
    import_script,
    only_run,
    read_scalars,
    run_script,
)

import tasks  # noqa: E402  (the repository is on sys.path via conftest)

hilp_offline = import_script("hilp_offline")
TINY = ["--offline-steps", 40, "--hilp-log-frequency", 20, "--hilp-batch-size", 64, "--hilp-hidden-dim", 16,
        "--total-timesteps", 400, "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 2,
        "--updates-per-step", 2, "--num-qs", 4, "--eval-frequency", 200, "--eval-episodes", 1,
        "--rnd-learning-starts", 150, "--rm-learning-starts", 150]  # fmt: skip


@pytest.fixture(scope="module")
def hilp_run(datasets, tmp_path_factory):
    cwd = tmp_path_factory.mktemp("hilp")
    run_script(
        "hilp_offline.py",
        "--env",
        "antmaze-tiny-v0",
        "--dataset-id",
        datasets["antmaze_id"],
        *TINY,
        cwd=cwd,
    )
    return only_run(cwd)


def test_runs_end_to_end(hilp_run):
    scalars = read_scalars(hilp_run)
    for tag in ("offline/hilp_value_loss", "offline/skill_value_loss", "offline/skill_critic_loss", "offline/skill_actor_loss",
                "offline/step_time", "charts/SPS", "charts/coverage", "eval/success_rate", "losses/qf_loss",
                "losses/rm_mask_loss", "losses/rnd_loss"):  # fmt: skip
        assert tag in scalars, tag
    assert all(math.isfinite(value) for values in scalars.values() for _, value in values)
    assert (hilp_run / "skills.pt").exists()


def test_online_with_hilp_skills_reuses_the_checkpoint(hilp_run, datasets, tmp_path):
    # "Online w/ HILP Skills": no offline data online, so with pretrained skills no dataset is needed at all
    result = run_script("hilp_offline.py", "--env", "antmaze-tiny-v0", *TINY, "--offline-ratio", 0, "--no-rnd-offline",
                        "--skill-checkpoint", hilp_run / "skills.pt", cwd=tmp_path)  # fmt: skip
    assert "pretraining skipped" in result.stdout and "offline data" not in result.stdout
    scalars = read_scalars(only_run(tmp_path))
    assert "losses/qf_loss" in scalars and not any(
        tag.startswith(("offline/", "losses/rm_")) for tag in scalars
    )
    skills = hilp_run / "skills.pt"
    refused = run_script("hilp_offline.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY,
                         "--skill-dim", 8, "--skill-checkpoint", skills, cwd=tmp_path, check=False)  # fmt: skip
    assert (
        refused.returncode == 2
        and "skill_dim=32" in refused.stderr
        and "Traceback" not in refused.stderr
    )


def test_a_resumed_run_logs_what_an_uninterrupted_run_logs(hilp_run, datasets, tmp_path):
    args = ["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY, "--skill-checkpoint",
            hilp_run / "skills.pt"]  # fmt: skip
    check_resume_at_an_episode_end("hilp_offline.py", args, tmp_path)


def test_goal_sampler():
    ends = np.zeros(300, dtype=bool)
    ends[[99, 199, 299]] = True
    last = torch.as_tensor(hilp_offline.last_index_of_episode(ends))
    assert last[0] == 99 and last[99] == 99 and last[100] == 199 and last[250] == 299
    torch.manual_seed(0)
    index = torch.full((20000,), 150)
    goals, success = hilp_offline.sample_goals(index, last, p_trajgoal=0.625, gamma=0.99, size=300)
    trajectory = (goals >= 150) & (goals <= 199)
    assert (goals[~trajectory] >= 0).all() and (goals <= 299).all()
    # 62.5% trajectory goals, plus the random goals that happen to land in 150..199 (37.5% x 50/300)
    assert trajectory.float().mean().item() == pytest.approx(0.625 + 0.375 * 50 / 300, abs=0.015)
    # offsets past the episode end are capped at its last state
    assert (goals == 199).float().mean().item() > 0.3
    offsets = (goals[trajectory] - 150).float()
    assert 10 < offsets.mean().item() < 40  # geometric(0.01) capped at 49
    assert success.mean().item() == pytest.approx((goals == 150).float().mean().item())
    assert torch.equal(success, (goals == index).float())


class Settings:
    hilp_gamma, value_expectile, skill_expectile, awr_temperature = 0.99, 0.95, 0.9, 10.0


def test_value_loss_conventions():
    torch.manual_seed(0)
    hilp = hilp_offline.HILP(3, 2, 16, 4)
    obs = torch.randn(5, 3)
    values = hilp.values(hilp.phi, obs, obs)
    # V(s, s) = 0
    assert values.shape == (2, 5) and torch.allclose(values, torch.full_like(values, -(1e-6**0.5)))
    other = hilp.values(hilp.phi, obs, torch.randn(5, 3))
    assert (other < 0).all()  # V = -distance <= 0, and the reward is -1 per step with 0 at the goal
    assert hilp_offline.expectile_loss(
        torch.tensor(1.0), torch.tensor(2.0), 0.95
    ).item() == pytest.approx(0.95 * 4)
    assert hilp_offline.expectile_loss(
        torch.tensor(-1.0), torch.tensor(2.0), 0.95
    ).item() == pytest.approx(0.05 * 4)
    batch = hilp_offline.Batch(
        obs, torch.rand(5, 2) * 2 - 1, torch.zeros(5), torch.ones(5), torch.randn(5, 3)
    )
    skills = hilp_offline.random_skills(5, 4, "cpu")
    _, losses = hilp_offline.hilp_losses(hilp, batch, obs, torch.ones(5), skills, Settings)
    # goal = current state and success: reward 0 and mask 0, so the TD target is 0 and V(s, s) ~ 0 gives ~0 loss
    assert losses["hilp_value_loss"].item() < 1e-5


def test_skill_reward_and_directions():
    torch.manual_seed(0)
    hilp = hilp_offline.HILP(3, 2, 16, 4)
    skills = hilp_offline.random_skills(1000, 4, "cpu")
    torch.testing.assert_close(skills.norm(dim=-1), torch.ones(1000))
    assert skills.mean(0).abs().max() < 0.1  # isotropic
    zero = hilp_offline.unit_skill(torch.zeros(2, 4))
    assert torch.equal(zero, torch.zeros(2, 4))  # the zero vector stays zero, no NaN
    # relabelled segment: the label is tanh of the unit direction phi(s_t+H) - phi(s_t)
    rng = np.random.default_rng(0)
    dataset = tasks.Dataset(rng.standard_normal((8, 3), np.float32), np.zeros((8, 2), np.float32),
                                   -np.ones(8, np.float32), np.zeros(8, bool), rng.standard_normal((8, 3), np.float32),
                                   np.eye(8, dtype=bool)[7])  # fmt: skip
    starts = hilp_offline.segment_starts(dataset.episode_ends, 4)
    hl = hilp_offline.relabel_segments(dataset, starts, hilp, 4, 0.99, "cpu")
    obs, later = (
        torch.as_tensor(dataset.observations[2]),
        torch.as_tensor(dataset.next_observations[5]),
    )
    direction = hilp.represent(later) - hilp.represent(obs)
    # atol 1e-5: the relabelling runs phi on a batch, this check on one row (float32 sums in another order)
    np.testing.assert_allclose(
        hl["actions"][2], torch.tanh(direction / direction.norm()).detach().numpy(), atol=1e-5
    )
    assert np.abs(hl["actions"]).max() <= np.tanh(1.0) + 1e-6
    np.testing.assert_array_equal(hl["next_observations"][2], dataset.next_observations[5])
    assert hl["rewards"][0] == pytest.approx(-(1 + 0.99 + 0.99**2 + 0.99**3))


def random_dataset(size=200, episode_length=50):
    rng = np.random.default_rng(0)
    ends = np.zeros(size, dtype=bool)
    ends[episode_length - 1 :: episode_length] = True
    obs = rng.standard_normal((size, 3)).astype(np.float32)
    return tasks.Dataset(obs, rng.uniform(-1, 1, (size, 2)).astype(np.float32), -np.ones(size, np.float32),
                                np.zeros(size, bool), rng.standard_normal((size, 3)).astype(np.float32), ends)  # fmt: skip


@pytest.mark.parametrize("fixed", [True, False])
def test_skill_sampling_per_batch_or_fixed(fixed, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    seen, original = [], hilp_offline.hilp_losses

    def recording(hilp, batch, goals, success, skills, args):
        seen.append(skills.clone())
        return original(hilp, batch, goals, success, skills, args)

    monkeypatch.setattr(hilp_offline, "hilp_losses", recording)
    flags = ["--offline-steps", "3", "--hilp-batch-size", "8", "--skill-dim", "4"] + (
        ["--hilp-fixed-skills"] if fixed else []
    )
    args = hilp_offline.tyro.cli(hilp_offline.Args, args=flags)
    torch.manual_seed(0)
    hilp = hilp_offline.HILP(3, 2, 16, 4)
    hilp_offline.pretrain_hilp(hilp, random_dataset(), args, "fake_run", "cpu")
    assert len(seen) == 3 and all(s.shape == (8, 4) for s in seen)
    # the fork's behaviour only with the flag
    assert all(torch.equal(seen[0], s) for s in seen) == fixed


def test_skill_critic_target_uses_the_current_phi_and_skill_value():
    torch.manual_seed(0)
    hilp = hilp_offline.HILP(3, 2, 16, 4)
    for target in hilp.phi_target.parameters():  # make the targets differ from the online networks
        target.data.add_(1.0)
    obs, next_obs, actions = torch.randn(6, 3), torch.randn(6, 3), torch.rand(6, 2) * 2 - 1
    batch = hilp_offline.Batch(obs, actions, torch.zeros(6), torch.ones(6), next_obs)
    skills = hilp_offline.random_skills(6, 4, "cpu")
    _, losses = hilp_offline.hilp_losses(
        hilp, batch, torch.randn(6, 3), torch.zeros(6), skills, Settings
    )
    with torch.no_grad():
        # phi_1, current parameters
        reward = ((hilp.phi[0](next_obs) - hilp.phi[0](obs)) * skills).sum(-1)
        target = reward + 0.99 * hilp.skill_value(next_obs, skills).squeeze(-1)  # no done mask
        q = torch.stack([critic(obs, skills, actions).squeeze(-1) for critic in hilp.skill_critics])
    assert losses["skill_critic_loss"].item() == pytest.approx(
        (q - target).pow(2).mean(1).sum().item(), rel=1e-5
    )


def test_value_loss_against_the_formula():
    torch.manual_seed(0)
    hilp = hilp_offline.HILP(3, 2, 16, 4)
    for target in hilp.phi_target.parameters():
        target.data.add_(0.3 * torch.randn_like(target))
    obs, next_obs, goals = torch.randn(32, 3), torch.randn(32, 3), torch.randn(32, 3)
    success = (torch.rand(32) < 0.3).float()
    batch = hilp_offline.Batch(obs, torch.zeros(32, 2), torch.zeros(32), torch.ones(32), next_obs)
    _, losses = hilp_offline.hilp_losses(
        hilp, batch, goals, success, hilp_offline.random_skills(32, 4, "cpu"), Settings
    )
    with torch.no_grad():

        def value(phi, a, b):
            return -(phi(a) - phi(b)).pow(2).sum(-1).clamp(min=1e-6).sqrt()

        reward, mask = success - 1, 1 - success
        next_targets = [value(phi, next_obs, goals) for phi in hilp.phi_target]
        advantage = (
            reward
            + 0.99 * mask * torch.minimum(*next_targets)
            - (value(hilp.phi_target[0], obs, goals) + value(hilp.phi_target[1], obs, goals)) / 2
        )
        expected = 0.0
        for phi, next_target in zip(hilp.phi, next_targets):
            difference = reward + 0.99 * mask * next_target - value(phi, obs, goals)
            expected += (torch.where(advantage >= 0, 0.95, 0.05) * difference.pow(2)).mean()
    assert losses["hilp_value_loss"].item() == pytest.approx(expected.item(), rel=1e-5)


def test_pretraining_resumes_from_its_checkpoint(datasets, tmp_path):
    args = ["--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *TINY, "--total-timesteps", 0,
            "--checkpoint-frequency", 30, "--hilp-fixed-skills"]  # fmt: skip
    run_script("hilp_offline.py", *args, cwd=tmp_path / "full")
    full_dir = only_run(tmp_path / "full")
    assert torch.load(full_dir / "checkpoint.pt", weights_only=True)["offline_step"] == 30
    run_script(
        "hilp_offline.py", *args, "--resume", full_dir / "checkpoint.pt", cwd=tmp_path / "resumed"
    )
    resumed_dir = only_run(tmp_path / "resumed")
    full, resumed = read_scalars(full_dir), read_scalars(resumed_dir)
    # step 40, the same value
    assert resumed["offline/hilp_value_loss"] == full["offline/hilp_value_loss"][-1:]
    skills = [
        torch.load(d / "skills.pt", weights_only=True)["skills"] for d in (full_dir, resumed_dir)
    ]
    assert all(torch.equal(skills[0][key], skills[1][key]) for key in skills[0])
