"""Refactors must not change what the scripts compute: short seeded runs of every script and every ablation flag log
the same scalars (value and step) as the ones recorded in tests/golden/scalars.json before the refactor.

Record them again only when a change is meant to alter the numbers, and say why in the commit:
    python tests/test_golden_scalars.py --write
Wall-clock tags are left out. Values are compared to 1e-5 relative: the runs are seeded and single-threaded, so on one
machine they repeat exactly; the tolerance only absorbs a last-bit difference of another CPU's float kernels.
"""

import json
import math
import sys
from pathlib import Path

import pytest
from conftest import SKILL_TINY, TIMING_TAGS, only_run, read_scalars, run_script

GOLDEN = Path(__file__).parent / "golden" / "scalars.json"
ANT = ["--env", "antmaze-tiny-v0", "--dataset-id", "{antmaze}"]
EXPLORE = ["--total-timesteps", 250, "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 2,
           "--num-qs", 4, "--eval-frequency", 125, "--eval-episodes", 1, "--rnd-learning-starts", 150,
           "--rm-learning-starts", 150]  # fmt: skip
SKILL = [*SKILL_TINY, "--total-timesteps", 300]  # online_traj_skill.py has no reward model
SUPE = [*SKILL, "--rm-learning-starts", 150]
HILP = ["--offline-steps", 40, "--hilp-log-frequency", 20, "--hilp-batch-size", 32, "--hilp-hidden-dim", 16,
        "--total-timesteps", 300, "--learning-starts", 100, "--batch-size", 16, "--hidden-dim", 16, "--utd-ratio", 2,
        "--updates-per-step", 2, "--num-qs", 4, "--eval-frequency", 200, "--eval-episodes", 1,
        "--rnd-learning-starts", 150, "--rm-learning-starts", 150]  # fmt: skip
CASES = {
    "explore": ("explore_baseline.py", [*ANT, *EXPLORE]),
    "explore-online": ("explore_baseline.py", [*ANT, *EXPLORE, "--offline-ratio", 0, "--no-rnd-offline"]),
    "explore-gt": ("explore_baseline.py", [*ANT, *EXPLORE, "--offline-relabel-type", "gt"]),
    "explore-pred-pointmaze": (
        "explore_baseline.py",
        ["--env", "pointmaze-umaze-v2", "--dataset-id", "{pointmaze}", *EXPLORE, "--offline-relabel-type", "pred"],
    ),  # fmt: skip
    "supe": ("supe.py", [*ANT, *SUPE]),
    "supe-gt": ("supe.py", [*ANT, *SUPE, "--offline-relabel-type", "gt"]),
    "supe-kl": ("supe.py", [*ANT, *SUPE, "--prior-kl-coef", 0.1]),
    "supe-no-rnd": ("supe.py", [*ANT, *SUPE, "--rnd-coef", 0]),
    "supe-horizon-2": ("supe.py", [*ANT, *SUPE, "--skill-horizon", 2]),
    "supe-online": ("supe.py", [*ANT, *SUPE, "--offline-ratio", 0, "--no-rnd-offline"]),
    "online-traj-skill": ("online_traj_skill.py", [*ANT, *SKILL]),
    "hilp": ("hilp_offline.py", [*ANT, *HILP]),
    "hilp-online": ("hilp_offline.py", [*ANT, *HILP, "--offline-ratio", 0, "--no-rnd-offline"]),
}


def run_case(name, datasets, cwd):
    script, flags = CASES[name]
    flags = [str(flag).format(antmaze=datasets["antmaze_id"], pointmaze=datasets["pointmaze_id"]) for flag in flags]
    run_script(script, *flags, cwd=cwd)
    scalars = read_scalars(only_run(cwd))
    return {tag: values for tag, values in sorted(scalars.items()) if tag not in TIMING_TAGS}


def differences(expected, actual):
    """The tags whose steps or values differ, one line each."""
    lines = [f"{tag}: missing" for tag in expected if tag not in actual]
    lines += [f"{tag}: new" for tag in actual if tag not in expected]
    for tag in set(expected) & set(actual):
        steps_expected, steps_actual = [s for s, _ in expected[tag]], [s for s, _ in actual[tag]]
        if steps_expected != steps_actual:
            lines.append(f"{tag}: steps {steps_expected} != {steps_actual}")
            continue
        for (step, want), (_, got) in zip(expected[tag], actual[tag]):
            if not math.isclose(want, got, rel_tol=1e-5, abs_tol=1e-6) and not (math.isnan(want) and math.isnan(got)):
                lines.append(f"{tag} at step {step}: {want} != {got}")
                break
    return lines


@pytest.mark.parametrize("name", sorted(CASES))
def test_scalars_match_the_recorded_ones(name, datasets, tmp_path):
    golden = json.loads(GOLDEN.read_text())
    assert name in golden, f"no recorded scalars for {name}: run python tests/test_golden_scalars.py --write"
    lines = differences(golden[name], run_case(name, datasets, tmp_path))
    assert not lines, f"{name}: the run no longer logs what it logged when recorded:\n" + "\n".join(lines)


def test_differences_notices_a_changed_value_or_step():
    expected = {"a": [[0, 1.0], [10, 2.0]]}
    assert differences(expected, {"a": [[0, 1.0], [10, 2.0]]}) == []
    assert differences(expected, {"a": [[0, 1.0], [10, 2.001]]}) == ["a at step 10: 2.0 != 2.001"]
    assert differences(expected, {"a": [[0, 1.0], [11, 2.0]]}) == ["a: steps [0, 10] != [0, 11]"]
    assert differences(expected, {"b": [[0, 1.0]]}) == ["a: missing", "b: new"]


if __name__ == "__main__" and "--write" in sys.argv:
    import tempfile

    sys.path.insert(0, str(Path(__file__).parent))
    import conftest

    with tempfile.TemporaryDirectory() as folder:
        datasets = conftest.build_datasets(Path(folder) / "minari")
        recorded = {}
        for name in sorted(CASES):
            print(f"recording {name}", flush=True)
            recorded[name] = run_case(name, datasets, Path(folder) / name)
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(recorded, indent=0, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
