"""What `--matmul-precision` does to one batched product of the critic ensemble (10 critics, batch 256, 256 -> 256) on
this machine: time and largest error against a float64 product, for the scripts' three settings (explore_baseline.py's
`set_matmul_precision`, on CPU) and, with `--jax-python`, for JAX's float32 einsum at its three precision levels
(`default` is what the official code uses; XLA's CPU backend may ignore them, and the error column shows whether).

    python benchmark/matmul_precision.py --jax-python JAXVENV/bin/python   # writes docs/benchmarks/matmul_precision.md
"""

import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import tyro

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the task module the scripts import
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)

# run by the JAX python: prints one "precision ms max_error" line per setting
JAX_SNIPPET = """
import time, sys, numpy as np, jax, jax.numpy as jnp
a, b = (np.random.default_rng(seed).standard_normal((10, 256, 256)).astype(np.float32) for seed in (0, 1))
exact = np.einsum("eij,ejk->eik", a.astype(np.float64), b.astype(np.float64))
for precision in ("default", "high", "highest"):
    product = jax.jit(lambda x, y: jnp.einsum("eij,ejk->eik", x, y, precision=precision))
    x, y = jnp.asarray(a), jnp.asarray(b)
    for _ in range(5):
        product(x, y).block_until_ready()
    start = time.perf_counter()
    for _ in range(int(sys.argv[1])):
        product(x, y).block_until_ready()
    ms = (time.perf_counter() - start) / int(sys.argv[1]) * 1e3
    print(precision, ms, float(np.abs(np.asarray(product(x, y)) - exact).max()))
"""


@dataclass
class Args:
    jax_python: Optional[str] = None
    """the python of a venv with jax (benchmark/jax_rlpd_worker.py says how to make one); left out: torch only"""
    calls: int = 200
    """products timed per setting"""
    out: str = "docs/benchmarks/matmul_precision.md"
    """the output table"""


def torch_rows(calls):
    import importlib.util

    import numpy as np
    import torch

    spec = importlib.util.spec_from_file_location("explore_baseline", REPO / "explore_baseline.py")
    explore = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(explore)
    torch.set_num_threads(1)
    a, b = (
        np.random.default_rng(seed).standard_normal((10, 256, 256)).astype(np.float32)
        for seed in (0, 1)
    )
    exact = np.einsum("eij,ejk->eik", a.astype(np.float64), b.astype(np.float64))
    x, y = torch.from_numpy(a), torch.from_numpy(b)
    rows, before = [], torch.get_float32_matmul_precision()
    for setting in ("tf32", "float32", "bf16"):
        explore.set_matmul_precision(setting, torch.device("cpu"))
        for _ in range(5):
            torch.bmm(x, y)
        start = time.perf_counter()
        for _ in range(calls):
            torch.bmm(x, y)
        ms = (time.perf_counter() - start) / calls * 1e3
        error = np.abs(torch.bmm(x, y).numpy() - exact).max()
        rows.append((f"torch {torch.__version__}", f"`--matmul-precision {setting}`", ms, error))
    torch.set_float32_matmul_precision(before)
    return rows


def main(args):
    check_writable(args.out)
    rows = torch_rows(args.calls)
    if args.jax_python:
        env = {
            **os.environ,
            "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
        }
        result = subprocess.run(
            [args.jax_python, "-c", JAX_SNIPPET, str(args.calls)],
            env=env,
            capture_output=True,
            text=True,
        )
        if result.returncode:
            raise SystemExit(
                f"error: the JAX snippet failed: {(result.stderr.strip().splitlines() or ['no output'])[-1]}"
            )
        version = subprocess.run(
            [args.jax_python, "-c", "import jax; print(jax.__version__)"],
            capture_output=True,
            text=True,
        )
        for line in result.stdout.split("\n"):
            if line.strip():
                precision, ms, error = line.split()
                rows.append(
                    (
                        f"jax {version.stdout.strip()}",
                        f'`precision="{precision}"`',
                        float(ms),
                        float(error),
                    )
                )
    flags = (
        [line for line in open("/proc/cpuinfo").read().split("\n") if line.startswith("flags")][:1]
        if os.path.exists("/proc/cpuinfo")
        else []
    )
    has = {
        flag: "yes" if flags and flag in flags[0].split() else "no"
        for flag in ("amx_bf16", "amx_fp16")
    }
    command = "python benchmark/matmul_precision.py" + (
        " --jax-python JAXVENV/bin/python" if args.jax_python else ""
    )
    lines = [
        "# One critic-ensemble product (10 x [256, 256] @ [256, 256], float32 inputs) at each precision setting, one thread",
        "",
        f"`{command}`",
        "",
        f"{platform.machine()}, {os.cpu_count()} CPUs, amx_bf16: {has['amx_bf16']}, amx_fp16: {has['amx_fp16']}; "
        f"{args.calls} products per setting. Error: the largest absolute difference from the float64 product (its "
        "entries have a standard deviation of 16).",
        "",
        "| library | setting | ms per product | max error |",
        "|-|-|-|-|",
        *(
            f"| {library} | {setting} | {ms:.3f} | {error:.1e} |"
            for library, setting, ms, error in rows
        ),
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(tyro.cli(Args))
