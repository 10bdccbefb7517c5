"""online_traj_skill.py: the same skills as supe.py, online data only; skills.pt is interchangeable with supe.py's."""

import math

from conftest import (
    SKILL_TINY,
    check_resume_at_an_episode_end,
    import_script,
    only_run,
    read_scalars,
    run_script,
)

online_traj_skill = import_script("online_traj_skill")


def test_runs_end_to_end_without_offline_data_online(datasets, tmp_path):
    result = run_script("online_traj_skill.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"],
                        *SKILL_TINY, "--save-model", cwd=tmp_path)  # fmt: skip
    run_dir = only_run(tmp_path)
    scalars = read_scalars(run_dir)
    for tag in ("offline/recon_loss", "offline/kl_loss", "charts/SPS", "charts/coverage", "eval/success_rate",
                "losses/qf_loss", "losses/actor_loss", "losses/rnd_loss"):  # fmt: skip
        assert tag in scalars, tag
    # no reward model: nothing offline to label
    assert not any(tag.startswith("losses/rm_") for tag in scalars)
    assert all(math.isfinite(value) for values in scalars.values() for _, value in values)
    assert (run_dir / "skills.pt").exists() and "segments of 4 steps" in result.stdout
    # online minibatches only, by construction
    assert "offline_ratio" not in online_traj_skill.Args.__dataclass_fields__


def test_skills_are_interchangeable_with_supe(datasets, supe_run, tmp_path):
    # supe.py's skills run here without any dataset at all
    result = run_script("online_traj_skill.py", "--env", "antmaze-tiny-v0", *SKILL_TINY, "--skill-checkpoint",
                        supe_run / "skills.pt", cwd=tmp_path / "from_supe")  # fmt: skip
    assert "pretraining skipped" in result.stdout and "offline data" not in result.stdout
    assert "losses/qf_loss" in read_scalars(only_run(tmp_path / "from_supe"))
    # and the reverse: online_traj_skill.py's skills in supe.py
    run_script("online_traj_skill.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *SKILL_TINY,
               "--total-timesteps", 100, cwd=tmp_path / "pretrain")  # fmt: skip
    skills = only_run(tmp_path / "pretrain") / "skills.pt"
    result = run_script("supe.py", "--env", "antmaze-tiny-v0", "--dataset-id", datasets["antmaze_id"], *SKILL_TINY,
                        "--skill-checkpoint", skills, cwd=tmp_path / "to_supe")  # fmt: skip
    assert "pretraining skipped" in result.stdout


def test_a_resumed_run_logs_what_an_uninterrupted_run_logs(datasets, supe_run, tmp_path):
    args = ["--env", "antmaze-tiny-v0", *SKILL_TINY, "--skill-checkpoint", supe_run / "skills.pt"]
    check_resume_at_an_episode_end("online_traj_skill.py", args, tmp_path)
