"""Refactors must not change what the scripts compute: short seeded runs of every script and every ablation flag log
the same scalars (value and step) as the ones recorded in tests/golden/scalars.json before the refactor.

Record them again only when a change is meant to alter the numbers, and say why in the commit:
    python tests/test_golden_scalars.py --write

What it guarantees, and on which CPUs. A seeded RL run is chaotic: a last-bit difference in one early product grows
to 1-4 % of a loss by step 200. By default MKL, ATen and oneDNN each pick their float kernels by the CPU (MKL by its
vendor too), so the default numbers hold only on the kind of CPU that made them. These runs therefore pin the
kernels to portable code paths (PORTABLE_KERNELS, set by the test for its subprocesses): MKL's conditional numerical
reproducibility in its Intel- and AMD-compatible branch, ATen's and oneDNN's baseline instruction sets, and NumPy
without its dispatched SIMD loops. Pinned, the runs repeat bit for bit on one machine and do not depend on the
instruction sets the CPU offers (test_the_scalars_do_not_depend_on_the_instruction_sets_offered restricts them
further and gets the same numbers), so the recorded values are meant to hold on any x86-64 CPU with AVX2 and FMA
(glibc's libm picks its FMA variants there), Intel and AMD alike. What one machine cannot show is that MKL's
compatible branch gives the same bits on the other vendor's CPU: the recording names its CPU, and a failure names
both. The tolerance (1e-5 relative) only absorbs printing and summation noise; it does not make other kernels pass.
The pinned paths are slower, which these tiny runs do not notice; the scripts themselves run on the fast kernels.
"""

import json
import math
import os
import platform
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
from conftest import SKILL_TINY, TIMING_TAGS, only_run, read_scalars, run_script

# documented switches: MKL_CBWR (MKL's conditional numerical reproducibility; COMPATIBLE is its SSE2 branch made for
# Intel and non-Intel CPUs alike, STRICT its bitwise mode), ATEN_CPU_CAPABILITY (torch's kernel dispatch),
# ONEDNN_MAX_CPU_ISA (oneDNN's), NPY_DISABLE_CPU_FEATURES (NumPy's dispatched loops; unknown names are ignored)
PORTABLE_KERNELS = {
    "MKL_CBWR": "COMPATIBLE,STRICT",
    "ATEN_CPU_CAPABILITY": "default",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
}
# fewer instruction sets again, as an older CPU would offer: with the kernels pinned they must not change a number
FEWER_INSTRUCTION_SETS = {
    **PORTABLE_KERNELS,
    "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
    "OPENBLAS_CORETYPE": "Prescott",
}
VERSIONED = ("torch", "numpy", "mujoco", "gymnasium", "gymnasium-robotics", "minari")


def this_machine():
    """The CPU (model and the instruction sets that choose float kernels) and the versions that shape the numbers."""
    cpuinfo = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    fields = dict(line.split(":", 1) for line in cpuinfo.splitlines() if ":" in line)
    fields = {key.strip(): value.strip() for key, value in fields.items()}
    flags = fields.get("flags", "").split()
    isa = [flag for flag in ("avx2", "fma", "avx512f", "avx512_bf16", "amx_tile") if flag in flags]
    cpu = fields.get("model name") or platform.processor() or platform.machine()
    return {"cpu": f"{cpu} [{' '.join(isa)}]", **{name: version(name) for name in VERSIONED}}


def describe(machine):
    return ", ".join(f"{key} {value}" for key, value in machine.items())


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
    "explore-online": (
        "explore_baseline.py",
        [*ANT, *EXPLORE, "--offline-ratio", 0, "--no-rnd-offline"],
    ),
    "explore-gt": ("explore_baseline.py", [*ANT, *EXPLORE, "--offline-relabel-type", "gt"]),
    "explore-pred-pointmaze": (
        "explore_baseline.py",
        [
            "--env",
            "pointmaze-umaze-v2",
            "--dataset-id",
            "{pointmaze}",
            *EXPLORE,
            "--offline-relabel-type",
            "pred",
        ],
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


def run_case(name, datasets, cwd, kernels=PORTABLE_KERNELS):
    script, flags = CASES[name]
    flags = [
        str(flag).format(antmaze=datasets["antmaze_id"], pointmaze=datasets["pointmaze_id"])
        for flag in flags
    ]
    run_script(script, *flags, cwd=cwd, env=kernels)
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
            if not math.isclose(want, got, rel_tol=1e-5, abs_tol=1e-6) and not (
                math.isnan(want) and math.isnan(got)
            ):
                lines.append(f"{tag} at step {step}: {want} != {got}")
                break
    return lines


def check_against_the_recording(name, datasets, cwd, kernels=PORTABLE_KERNELS):
    golden = json.loads(GOLDEN.read_text())
    assert name in golden, (
        f"no recorded scalars for {name}: run python tests/test_golden_scalars.py --write"
    )
    lines = differences(golden[name], run_case(name, datasets, cwd, kernels))
    recorded, running = (
        describe(golden.get("recorded_on", {"cpu": "unknown"})),
        describe(this_machine()),
    )
    where = f"recorded on: {recorded}\nrunning on:  {running}"
    if recorded != running:
        where += "\n(if only the machine differs, the pinned kernels do not hold across these two: say so in an issue)"
    assert not lines, (
        f"{name}: the run no longer logs what it logged when recorded\n{where}\n" + "\n".join(lines)
    )


@pytest.mark.parametrize("name", sorted(CASES))
def test_scalars_match_the_recorded_ones(name, datasets, tmp_path):
    check_against_the_recording(name, datasets, tmp_path)


def test_the_scalars_do_not_depend_on_the_instruction_sets_offered(datasets, tmp_path):
    """MKL held to SSE4.2 and OpenBLAS to its oldest x86-64 kernels, as on an older CPU: still the recorded numbers."""
    check_against_the_recording("explore", datasets, tmp_path, kernels=FEWER_INSTRUCTION_SETS)


def test_the_kernel_pinning_is_in_force():
    """torch honours ATEN_CPU_CAPABILITY (a torch that stopped reading it would silently unpin every run)."""
    code = "import torch; print(torch.backends.cpu.get_cpu_capability())"
    env = {**os.environ, **PORTABLE_KERNELS}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert result.stdout.strip() == "DEFAULT"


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
        recorded = {"recorded_on": this_machine()}
        for name in sorted(CASES):
            print(f"recording {name}", flush=True)
            recorded[name] = run_case(name, datasets, Path(folder) / name)
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(recorded, indent=0, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
