"""Float32 matrix-product routes for the critic ensemble on one CPU thread: which one runs the products of
explore_baseline.py's `EnsembleLinear` (`torch.bmm(x, weight) + bias`, x [E, B, in], weight [E, in, out]) fastest
at float32 error.

The products are the layer's forward (x @ W + b) and the two products of its backward, dX = dY @ W^T and
dW = X^T @ dY, passed as autograd passes them (transposed views), for E members, B rows per member and square
layers of width W. Every route is timed in blocks of calls, round-robin with all the others (the order rotated every
round), so that load drift hits them alike; the first round is a warm-up and dropped. A time is the CPU time of the
process per call (`time.process_time`, which leaves out the time it waits for a core on a shared machine, and
counts every thread of the process: XLA keeps threads of its own); the wall time stands beside it. A ratio is a
route's block over torch.bmm's block of the same round, median [min-max] over rounds. The error is
max |C - C64| / max |C64|, C64 the float64 product of the same float32 inputs. An FMA loop (C, compiled here with
gcc) measures the core's float32 ceiling in the same rounds.

Routes that need a process of their own (MKL's environment variables are read at start; JAX) are workers: this
script with `--role worker` (torch.bmm), or a JAX snippet run by `--jax-python`; they time blocks on request.

    OMP_NUM_THREADS=1 python benchmark/gemm_routes.py --jax-python JAXVENV/bin/python \\
        --out docs/benchmarks/gemm_routes.md

JAXVENV: `python3 -m venv JAXVENV && JAXVENV/bin/pip install "jax==0.4.30" "jaxlib==0.4.30" "numpy==1.26.4"`.
"""

import ctypes
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Literal, Optional
from unittest import mock

import numpy as np
import torch
import torch.nn.functional as F
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the run module
from experiment import check_writable  # noqa: E402  (an output path is checked before any work)

PRODUCTS = ["forward", "dX", "dW"]
PRODUCT_NAMES = {"forward": "forward x@W+b", "dX": "dX = dY@W^T", "dW": "dW = X^T@dY"}
BASELINE = "torch.bmm"
FLOAT32_LEVEL = 1e-5  # relative error below this: float32 rounding (bfloat16 inputs give ~1e-3)
ISA_FLAGS = [
    "avx2",
    "fma",
    "avx512f",
    "avx512bw",
    "avx512_bf16",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
]

FMA_C = r"""
#include <immintrin.h>
/* 12 independent chains of 8-wide float32 FMAs, 192 FLOP per iteration, no memory traffic. Distinct starting
   values and named variables: equal chains would be merged by the compiler, an array kept in memory */
#define STEP(i) a##i = _mm256_fmadd_ps(a##i, m, c);
#define START(i) __m256 a##i = _mm256_set1_ps(1.0f + 0.1f * i);
float fma_loop(long iterations) {
  const __m256 m = _mm256_set1_ps(0.999999f), c = _mm256_set1_ps(1e-7f);
  START(0) START(1) START(2) START(3) START(4) START(5) START(6) START(7) START(8) START(9) START(10) START(11)
  for (long i = 0; i < iterations; i++) {
    STEP(0) STEP(1) STEP(2) STEP(3) STEP(4) STEP(5) STEP(6) STEP(7) STEP(8) STEP(9) STEP(10) STEP(11)
  }
  __m256 s = _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(a0, a1), _mm256_add_ps(a2, a3)),
                           _mm256_add_ps(_mm256_add_ps(a4, a5), _mm256_add_ps(a6, a7)));
  s = _mm256_add_ps(s, _mm256_add_ps(_mm256_add_ps(a8, a9), _mm256_add_ps(a10, a11)));
  float out[8];
  _mm256_storeu_ps(out, s);
  return out[0];
}
"""
FMA_FLOP = 192
# the usual "pretend to be an Intel CPU" shim: MKL asks this function whether to take its Intel code paths
FAKE_INTEL_C = "int mkl_serv_intel_cpu_true(void) { return 1; }\n"

# run by the JAX python with the shapes as JSON: the same worker protocol as the torch worker
JAX_WORKER = r"""
import json, sys, time
import numpy as np, jax, jax.numpy as jnp
spec = json.loads(sys.argv[1])
subscripts = {"forward": "ebi,eio->ebo", "dX": "ebo,eio->ebi", "dW": "ebi,ebo->eio"}
calls, errors, estimate = {}, {}, {}
for product, batch, width in spec["shapes"]:
    key = f"{product} {batch} {width}"
    rng = np.random.default_rng(0)
    x, g = rng.standard_normal((2, spec["members"], batch, width), dtype=np.float32)
    w = rng.standard_normal((spec["members"], width, width), dtype=np.float32)
    b = rng.standard_normal((spec["members"], 1, width), dtype=np.float32)
    s = subscripts[product]
    if product == "forward":
        f = jax.jit(lambda p, q, r, s=s: jnp.einsum(s, p, q) + r)
        args, exact = (x, w, b), np.einsum(s, x.astype(np.float64), w.astype(np.float64)) + b
    elif product == "dX":
        f = jax.jit(lambda p, q, s=s: jnp.einsum(s, p, q))
        args, exact = (g, w), np.einsum(s, g.astype(np.float64), w.astype(np.float64))
    else:
        f = jax.jit(lambda p, q, s=s: jnp.einsum(s, p, q))
        args, exact = (x, g), np.einsum(s, x.astype(np.float64), g.astype(np.float64))
    args = [jnp.asarray(a) for a in args]
    out = np.asarray(f(*args).block_until_ready())
    errors[key] = float(np.abs(out - exact).max() / np.abs(exact).max())
    f(*args).block_until_ready()
    start = time.process_time()
    f(*args).block_until_ready()
    estimate[key] = time.process_time() - start
    calls[key] = (f, args)
print(json.dumps({"ready": True, "errors": errors, "estimate": estimate,
                  "info": {"version": f"jax {jax.__version__}"}}), flush=True)
for line in sys.stdin:
    request = json.loads(line)
    if request.get("quit"):
        break
    f, args = calls[request["key"]]
    best, wall, cpu = float("inf"), time.perf_counter(), time.process_time()
    for _ in range(request["n"]):
        start = time.perf_counter()
        f(*args).block_until_ready()
        best = min(best, time.perf_counter() - start)
    print(json.dumps({"cpu": time.process_time() - cpu, "wall": time.perf_counter() - wall, "best": best}),
          flush=True)
"""


@dataclass
class Args:
    out: str = "/tmp/gemm_routes.md"
    """the markdown table (the committed copy is docs/benchmarks/gemm_routes.md)"""
    rounds: int = 6
    """interleaved rounds; the first is a warm-up and dropped"""
    block_ms: float = 40.0
    """CPU time a block of calls aims at (the calls per block are set from one call before the rounds)"""
    members: int = 10
    """critics in the ensemble (the paper's 10)"""
    batches: List[int] = field(default_factory=lambda: [256, 5120])
    """rows per member: one minibatch (256) and one UTD-20 call's 20 minibatches at once (5120)"""
    widths: List[int] = field(default_factory=lambda: [256, 64])
    """layer widths: the paper's 256 and the sweeps' 64"""
    jax_python: Optional[str] = None
    """the python of a venv with jax (the module docstring says how to make one); left out: no JAX row"""
    inductor: bool = True
    """include the torch.compile routes (one compilation per shape and mode first: minutes in all)"""
    mkl_env: bool = True
    """include MKL's environment switches (forward products only, a worker process each)"""
    role: Literal["driver", "worker"] = "driver"
    """driver: run the comparison; worker: torch.bmm in a process of its own (started by the driver)"""
    spec: str = ""
    """worker: the members and shapes as JSON (set by the driver)"""


def fail(message):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


class NotApplicable(Exception):
    """The route has no form for this product (the table leaves the row out)."""


def make_operands(members, batch, width):
    """x, dY standard normal [E, B, W]; W [E, W, W]; b [E, 1, W]: the same draws in every process."""
    rng = np.random.default_rng(0)
    x, g = rng.standard_normal((2, members, batch, width), dtype=np.float32)
    w = rng.standard_normal((members, width, width), dtype=np.float32)
    b = rng.standard_normal((members, 1, width), dtype=np.float32)
    t = types.SimpleNamespace(xn=x, gn=g, wn=w, bn=b)
    t.x, t.g, t.w, t.b = (torch.from_numpy(a) for a in (x, g, w, b))
    t.wt = t.w.transpose(
        1, 2
    ).contiguous()  # the weight stored [E, out, in], as nn.Linear stores it
    return t


def exact_product(product, t):
    x, g, w, b = (a.astype(np.float64) for a in (t.xn, t.gn, t.wn, t.bn))
    if product == "forward":
        return x @ w + b
    if product == "dX":
        return g @ w.transpose(0, 2, 1)
    return x.transpose(0, 2, 1) @ g


def transposed(run):
    """Mark a route's function whose result is dW^T ([E, out, in], the weight stored [out, in])."""
    run.transposed = True
    return run


def relative_error(run, exact):
    if getattr(run, "no_product", False) or getattr(run, "no_error", False):
        return None
    result = run()
    if isinstance(result, torch.Tensor):
        result = result.to_dense() if result.is_mkldnn else result
        result = result.float().numpy()
    result = np.asarray(result, dtype=np.float64)
    if getattr(run, "transposed", False):
        result = result.transpose(0, 2, 1)
    return float(np.abs(result - exact).max() / np.abs(exact).max())


# ---- the routes: each takes (product, operands) and returns a function of no arguments ----


def bmm(product, t):
    """what EnsembleLinear calls, and what autograd calls for its backward"""
    if product == "forward":
        return lambda: torch.bmm(t.x, t.w) + t.b
    if product == "dX":
        return lambda: torch.bmm(t.g, t.w.transpose(1, 2))
    return lambda: torch.bmm(t.x.transpose(1, 2), t.g)


def bmm_out(product, t):
    """torch.bmm into an output allocated once (out=), the bias added in place: the product without a fresh
    output's page faults"""
    a, b = {
        "forward": (t.x, t.w),
        "dX": (t.g, t.w.transpose(1, 2)),
        "dW": (t.x.transpose(1, 2), t.g),
    }[product]
    out = torch.empty(a.shape[0], a.shape[1], b.shape[2])
    if product == "forward":
        return lambda: torch.bmm(a, b, out=out).add_(t.b)
    return lambda: torch.bmm(a, b, out=out)


def fresh_output(product, t):
    """no product: a new output of the product's size, written once (torch.empty(...).fill_), the part of a call
    that is the allocation and its first touch"""
    if product == "dW":
        shape = (t.x.shape[0], t.x.shape[2], t.g.shape[2])
    else:
        shape = tuple(t.x.shape)
    run = lambda: torch.empty(shape).fill_(1.0)  # noqa: E731
    run.no_product = True
    return run


def cache_resident(product, t):
    """not the product: member 0's product ten times into one output, its operands reused (in cache); the same
    FLOPs as the ensemble's forward, for what MKL's kernel does when memory traffic is no limit"""
    if product != "forward":
        raise NotApplicable
    out, members = torch.empty(t.x.shape[1], t.w.shape[2]), range(t.x.shape[0])

    def run():
        for _ in members:
            torch.mm(t.x[0], t.w[0], out=out)

    run.no_error = True
    return run


def baddbmm(product, t):
    """the bias as baddbmm's input (copied into the output, then the product added)"""
    if product != "forward":
        raise NotApplicable
    return lambda: torch.baddbmm(t.b, t.x, t.w)


def einsum(product, t):
    """torch.einsum on the same tensors"""
    if product == "forward":
        return lambda: torch.einsum("ebi,eio->ebo", t.x, t.w) + t.b
    if product == "dX":
        return lambda: torch.einsum("ebo,eio->ebi", t.g, t.w)
    return lambda: torch.einsum("ebi,ebo->eio", t.x, t.g)


def mm_loop(product, t):
    """one torch.mm (torch.addmm for the forward) per member, into a preallocated output"""
    members = range(t.x.shape[0])
    if product == "forward":
        out = torch.empty_like(t.x)

        def run():
            for e in members:
                torch.addmm(t.b[e], t.x[e], t.w[e], out=out[e])
            return out

        return run
    a, b = (t.g, t.w.transpose(1, 2)) if product == "dX" else (t.x.transpose(1, 2), t.g)
    out = torch.empty(a.shape[0], a.shape[1], b.shape[2])

    def run():
        for e in members:
            torch.mm(a[e], b[e], out=out[e])
        return out

    return run


def linear_loop(product, t):
    """one F.linear per member with the weight stored [out, in], stacked (dW comes out as [out, in])"""
    members = range(t.x.shape[0])
    if product == "forward":
        return lambda: torch.stack([F.linear(t.x[e], t.wt[e], t.b[e, 0]) for e in members])
    if product == "dX":
        return lambda: torch.stack([F.linear(t.g[e], t.wt[e].t()) for e in members])
    return transposed(lambda: torch.stack([F.linear(t.g[e].t(), t.x[e].t()) for e in members]))


def bmm_weight_transposed(product, t):
    """torch.bmm with the weight stored [E, out, in] (forward on its transposed view; dW as [out, in])"""
    if product == "forward":
        return lambda: torch.bmm(t.x, t.wt.transpose(1, 2)) + t.b
    if product == "dX":
        return lambda: torch.bmm(t.g, t.wt)
    return transposed(lambda: torch.bmm(t.g.transpose(1, 2), t.x))


def bmm_contiguous(product, t):
    """torch.bmm after .contiguous() on the transposed operand (the copy is timed)"""
    if product == "forward":
        raise NotApplicable  # its operands are contiguous already
    if product == "dX":
        return lambda: torch.bmm(t.g, t.w.transpose(1, 2).contiguous())
    return lambda: torch.bmm(t.x.transpose(1, 2).contiguous(), t.g)


def onednn_linear(product, t):
    """oneDNN's inner product (torch.ops.mkldnn._linear_pointwise) per member on dense tensors, stacked
    (dW comes out as [out, in])"""
    members = range(t.x.shape[0])
    op = torch.ops.mkldnn._linear_pointwise
    if product == "forward":
        return lambda: torch.stack(
            [op(t.x[e], t.wt[e], t.b[e, 0], "none", [], "") for e in members]
        )
    if product == "dX":
        return lambda: torch.stack([op(t.g[e], t.w[e], None, "none", [], "") for e in members])
    return transposed(
        lambda: torch.stack([op(t.g[e].t(), t.x[e].t(), None, "none", [], "") for e in members])
    )


def onednn_prepacked(product, t):
    """the same with each weight reordered once for oneDNN (inference only: a trained weight changes)"""
    if product != "forward":
        raise NotApplicable
    batch, members = t.x.shape[1], range(t.x.shape[0])
    packed = [torch.ops.mkldnn._reorder_linear_weight(t.wt[e], batch) for e in members]
    op = torch.ops.mkldnn._linear_pointwise
    return lambda: torch.stack([op(t.x[e], packed[e], t.b[e, 0], "none", [], "") for e in members])


def mkldnn_tensors(product, t):
    """aten::mkldnn_linear and its backward ops on mkldnn-layout tensors (the to_mkldnn/to_dense copies timed)"""
    members = range(t.x.shape[0])
    if product == "forward":

        def run():
            outs = []
            for e in members:
                x, w = t.x[e].to_mkldnn(), t.wt[e].to_mkldnn()
                outs.append(torch._C._nn.mkldnn_linear(x, w, t.b[e, 0]).to_dense())
            return torch.stack(outs)

        return run
    if product == "dX":
        op = torch.ops.aten.mkldnn_linear_backward_input
        shape = list(t.x.shape[1:])
        return lambda: torch.stack(
            [_dense(op(shape, t.g[e].to_mkldnn(), t.wt[e])) for e in members]
        )
    op = torch.ops.aten.mkldnn_linear_backward_weights

    def run():
        outs = []
        for e in members:
            g, x, w = t.g[e].to_mkldnn(), t.x[e].to_mkldnn(), t.wt[e].to_mkldnn()
            outs.append(_dense(op(g, x, w, False)[0]))
        return torch.stack(outs)

    return transposed(run)


def _dense(tensor):
    return tensor.to_dense() if tensor.is_mkldnn else tensor


def mkl_packed(product, t):
    """MKL's packed GEMM (torch.ops.mkl._mkl_linear), each weight packed in the call, as training would need"""
    if product != "forward":
        raise NotApplicable
    batch, members = t.x.shape[1], range(t.x.shape[0])
    pack, op = torch.ops.mkl._mkl_reorder_linear_weight, torch.ops.mkl._mkl_linear
    return lambda: torch.stack(
        [op(t.x[e], pack(t.wt[e], batch), t.wt[e], t.b[e, 0], batch) for e in members]
    )


def mkl_prepacked(product, t):
    """the same with each weight packed once (what Inductor's freezing does for inference)"""
    if product != "forward":
        raise NotApplicable
    batch, members = t.x.shape[1], range(t.x.shape[0])
    packed = [torch.ops.mkl._mkl_reorder_linear_weight(t.wt[e], batch) for e in members]
    op = torch.ops.mkl._mkl_linear
    return lambda: torch.stack([op(t.x[e], packed[e], t.wt[e], t.b[e, 0], batch) for e in members])


def numpy_matmul(product, t):
    """numpy.matmul (numpy's own OpenBLAS) on the same arrays"""
    if product == "forward":
        return lambda: np.matmul(t.xn, t.wn) + t.bn
    if product == "dX":
        return lambda: np.matmul(t.gn, t.wn.transpose(0, 2, 1))
    return lambda: np.matmul(t.xn.transpose(0, 2, 1), t.gn)


def bf16_bmm(product, t):
    """torch.bmm on bfloat16 copies of the inputs: not float32, for scale (one minibatch only)"""
    if product != "forward" or t.x.shape[1] > 256:
        raise NotApplicable
    x, w, b = t.x.bfloat16(), t.w.bfloat16(), t.b.bfloat16()
    return lambda: torch.bmm(x, w) + b


def inductor(mode, backends, products):
    """A torch.compile route: `mode`, Inductor's GEMM backends `backends` (None: its default)."""

    def make(product, t):
        if product not in products:
            raise NotApplicable
        from torch._inductor import list_mode_options
        from torch._inductor.graph import GraphLowering

        if product == "forward":
            fn, args = (lambda x, w, b: torch.bmm(x, w) + b), (t.x, t.w, t.b)
        elif product == "dX":
            fn, args = (lambda g, w: torch.bmm(g, w.transpose(1, 2))), (t.g, t.w)
        else:
            fn, args = (lambda x, g: torch.bmm(x.transpose(1, 2), g)), (t.x, t.g)
        # a code object of its own: Dynamo keeps compiled graphs per code object, at most 8, and every route
        # and shape here compiles these same lambdas (past 8 it would run them eagerly)
        code = fn.__code__.replace(co_name=f"{product}_{len(make.kernels)}")
        fn = types.FunctionType(code, fn.__globals__)
        # options stay with the function (a config patch would not cover a recompilation); no FX graph
        # cache, so that the generated code is there to read
        options = {**(list_mode_options(mode) if mode else {}), "fx_graph_cache": False}
        if backends is not None:
            options["max_autotune_gemm_backends"] = backends
        compiled = torch.compile(fn, options=options, dynamic=False)
        code = []  # the generated module's source, to name the kernel Inductor chose
        with mock.patch.object(GraphLowering, "save_output_code", code.append):
            compiled(*args)
        code, shape = "\n".join(code), (product, *t.x.shape[1:])
        if "micro_gemm" in code:
            make.kernels[shape] = "CPP template"
        elif "extern_kernels.bmm" in code or "extern_kernels.baddbmm" in code:
            make.kernels[shape] = "aten bmm"
        else:
            make.kernels[shape] = "none generated"
        return lambda: compiled(*args)

    make.kernels = {}
    return make


IN_PROCESS = {
    BASELINE: bmm,
    "torch.bmm, out= preallocated": bmm_out,
    "a fresh output alone (no product)": fresh_output,
    "torch.mm, one member's operands reused (reference)": cache_resident,
    "torch.baddbmm": baddbmm,
    "torch.einsum": einsum,
    "torch.mm per member": mm_loop,
    "F.linear per member, weight [out, in]": linear_loop,
    "torch.bmm, weight stored [out, in]": bmm_weight_transposed,
    "torch.bmm on .contiguous() operands": bmm_contiguous,
    "oneDNN _linear_pointwise per member": onednn_linear,
    "oneDNN, weight prepacked (inference)": onednn_prepacked,
    "oneDNN mkldnn tensors (aten::mkldnn_linear)": mkldnn_tensors,
    "MKL packed GEMM (mkl::_mkl_linear)": mkl_packed,
    "MKL packed, weight prepacked (inference)": mkl_prepacked,
    "numpy.matmul (OpenBLAS)": numpy_matmul,
    "torch.bmm in bfloat16 (not float32)": bf16_bmm,
}
INDUCTOR = {
    "torch.compile, default": (None, None, ["forward"]),
    "torch.compile, max-autotune-no-cudagraphs": ("max-autotune-no-cudagraphs", None, ["forward"]),
    "torch.compile, max-autotune, CPP GEMM template only": (
        "max-autotune-no-cudagraphs",
        "CPP",
        PRODUCTS,
    ),
}
# environment switches read when a process starts: MKL's, and torch's transparent huge pages for large tensors
# (the shim's path is filled in at run time)
MKL_ENV = {
    "MKL: torch.bmm in a worker, no switch": {},
    "MKL: MKL_ENABLE_INSTRUCTIONS=AVX2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "MKL: MKL_ENABLE_INSTRUCTIONS=AVX512": {"MKL_ENABLE_INSTRUCTIONS": "AVX512"},
    "MKL: MKL_DEBUG_CPU_TYPE=5": {"MKL_DEBUG_CPU_TYPE": "5"},
    "MKL: LD_PRELOAD mkl_serv_intel_cpu_true shim": {"LD_PRELOAD": None},
    "torch: THP_MEM_ALLOC_ENABLE=1": {"THP_MEM_ALLOC_ENABLE": "1"},
}


def mkl_dispatch():
    """MKL's internal (undocumented) dispatch code in this process: mkl_serv_cpu_detect()."""
    try:
        lib = ctypes.CDLL(str(Path(torch.__file__).parent / "lib" / "libtorch_cpu.so"))
        return int(lib.mkl_serv_cpu_detect())
    except (OSError, AttributeError):
        return None


def timed_block(run, n):
    """CPU and wall seconds of n calls, and the fastest call's wall seconds (one that no other process
    interrupted, where a call is shorter than the scheduler's time slice)."""
    best, wall, cpu = float("inf"), time.perf_counter(), time.process_time()
    for _ in range(n):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    return time.process_time() - cpu, time.perf_counter() - wall, best


def worker(args):
    """torch.bmm at the given shapes, timed in blocks on request (stdin/stdout JSON lines)."""
    torch.set_num_threads(1)
    spec = json.loads(args.spec)
    calls, errors, estimate = {}, {}, {}
    for product, batch, width in spec["shapes"]:
        key = f"{product} {batch} {width}"
        t = make_operands(spec["members"], batch, width)
        run = bmm(product, t)
        errors[key] = relative_error(run, exact_product(product, t))
        run()
        estimate[key] = timed_block(run, 1)[0]
        calls[key] = run
    info = {"mkl_dispatch": mkl_dispatch()}
    print(
        json.dumps({"ready": True, "errors": errors, "estimate": estimate, "info": info}),
        flush=True,
    )
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("quit"):
            break
        cpu, wall, best = timed_block(calls[request["key"]], request["n"])
        print(json.dumps({"cpu": cpu, "wall": wall, "best": best}), flush=True)


class Worker:
    def __init__(self, command, env):
        self.stderr = tempfile.TemporaryFile(
            mode="w+"
        )  # a file: a full pipe would stall the worker
        self.process = subprocess.Popen(
            command,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.stderr,
            text=True,
        )
        for line in self.process.stdout:
            if line.startswith("{") and json.loads(line).get("ready"):
                self.ready = json.loads(line)
                return
        self.process.wait()
        self.stderr.seek(0)
        raise RuntimeError((self.stderr.read().strip().splitlines() or ["no output"])[-1])

    def block(self, key, n):
        self.process.stdin.write(json.dumps({"key": key, "n": n}) + "\n")
        self.process.stdin.flush()
        answer = json.loads(self.process.stdout.readline())
        return answer["cpu"], answer["wall"], answer["best"]

    def close(self):
        self.process.stdin.write(json.dumps({"quit": True}) + "\n")
        self.process.stdin.flush()
        self.process.wait()


def compile_c(source, directory, name, flags):
    """A shared library from C source with gcc, or None where gcc is missing or fails."""
    if shutil.which("gcc") is None:
        return None
    (directory / f"{name}.c").write_text(source)
    library = directory / f"{name}.so"
    result = subprocess.run(
        [
            "gcc",
            "-O2",
            *flags,
            "-shared",
            "-fPIC",
            str(directory / f"{name}.c"),
            "-o",
            str(library),
        ],
        capture_output=True,
    )
    return library if result.returncode == 0 else None


def fp32_precision_check():
    """Which library runs a float32 torch.bmm under each precision setting, from MKL's and oneDNN's verbose logs
    (in a subprocess: both read their verbose switch at start)."""
    snippet = (
        "import sys, torch\n"
        "torch.set_num_threads(1)\n"
        "x = torch.randn(10, 256, 256)\n"
        "torch.backends.mkldnn.matmul.fp32_precision = sys.argv[1]\n"
        "print('START', flush=True)\n"
        "torch.bmm(x, x)\n"
    )
    env = {**os.environ, "MKL_VERBOSE": "1", "ONEDNN_VERBOSE": "1"}
    rows = []
    for setting in ("ieee", "tf32", "bf16"):
        result = subprocess.run(
            [sys.executable, "-c", snippet, setting], env=env, capture_output=True, text=True
        )
        after = result.stdout.split("START", 1)[-1]
        libraries = [
            name
            for name, mark in (
                ("MKL", "MKL_VERBOSE SGEMM"),
                ("oneDNN", "onednn_verbose,v1,primitive,exec"),
            )
            if mark in after
        ]
        rows.append((setting, " and ".join(libraries) or "neither logged"))
    return rows


def cpu_header():
    info = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    fields = {}
    for line in info.splitlines():
        if ":" in line:
            name, value = (part.strip() for part in line.split(":", 1))
            fields.setdefault(name, value)
    flags = set(fields.get("flags", "").split())
    isa = ", ".join(f"{flag} {'yes' if flag in flags else 'no'}" for flag in ISA_FLAGS)
    model = fields.get("model name", platform.processor() or "unknown CPU")
    family = f"family {fields.get('cpu family', '?')}, model {fields.get('model', '?')}"
    return model, family, isa


def torch_config_lines():
    keep = ("Math Kernel Library", "MKL-DNN", "oneDNN", "CPU capability")
    lines = [line.strip(" -") for line in torch.__config__.show().splitlines()]
    return [line for line in lines if any(word in line for word in keep)]


def numpy_blas():
    try:
        config = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return f"{config.get('name', '?')} {config.get('version', '')}".strip()
    except (TypeError, KeyError):
        return "unknown BLAS"


def load_average():
    return " ".join(f"{value:.2f}" for value in os.getloadavg())


def median_range(values, digits=2):
    return (
        f"{statistics.median(values):.{digits}f} "
        f"[{min(values):.{digits}f}-{max(values):.{digits}f}]"
    )


def main(args):
    check_writable(args.out)
    if os.environ.get("OMP_NUM_THREADS") != "1":
        fail("run with OMP_NUM_THREADS=1 (MKL, oneDNN and numpy's OpenBLAS read it at start)")
    if args.rounds < 2 or args.block_ms <= 0 or args.members < 1:
        fail("--rounds must be at least 2, --block-ms above 0, --members at least 1")
    if not args.batches or not args.widths or min(args.batches + args.widths) < 1:
        fail("--batches and --widths take positive sizes")
    if args.jax_python and not Path(args.jax_python).exists():
        fail(f"--jax-python {args.jax_python} does not exist")
    torch.set_num_threads(1)
    load_before = load_average()
    started = time.time()
    shapes = [(p, b, w) for b in args.batches for w in args.widths for p in PRODUCTS]
    key = "{} {} {}".format
    flops = {key(p, b, w): 2 * args.members * b * w * w for p, b, w in shapes}
    scratch = Path(tempfile.mkdtemp(prefix="gemm_routes_"))

    def log(message):
        print(f"[{time.time() - started:6.0f} s] {message}", file=sys.stderr, flush=True)

    # every (route, shape): a block function, the error, calls per block
    cells, errors, failures, notes, no_flops = {}, {}, {}, {}, set()
    operands = {s: make_operands(args.members, s[1], s[2]) for s in shapes}
    exact = {s: exact_product(s[0], operands[s]) for s in shapes}
    makers = dict(IN_PROCESS)
    if args.inductor:
        for name, (mode, backends, products) in INDUCTOR.items():
            makers[name] = inductor(mode, backends, products)
    for name, make in makers.items():
        log(f"preparing {name}")
        for s in shapes:
            try:
                run = make(s[0], operands[s])
                errors[name, key(*s)] = relative_error(run, exact[s])
                run()
                one = timed_block(run, 1)[0]
            except NotApplicable:
                continue
            except Exception as error:  # a route that does not run here: said in the table
                failures[name, key(*s)] = (
                    f"{type(error).__name__}: {str(error).splitlines()[0][:160]}"
                )
                continue
            n = max(1, min(200, round(args.block_ms / 1e3 / max(one, 1e-6))))
            cells[name, key(*s)] = (lambda run=run, n=n: timed_block(run, n), n)
            if getattr(run, "no_product", False):
                no_flops.add(name)
        if hasattr(make, "kernels"):
            notes[name] = make.kernels

    workers = {}
    if args.mkl_env:
        shim = compile_c(FAKE_INTEL_C, scratch, "fake_intel", [])
        forward = [s for s in shapes if s[0] == "forward"]
        spec = json.dumps({"members": args.members, "shapes": forward})
        for name, variables in MKL_ENV.items():
            if "LD_PRELOAD" in variables:
                if shim is None:
                    failures[name, "all"] = "not run: no C compiler (gcc) to build the shim"
                    continue
                variables = {"LD_PRELOAD": str(shim)}
            log(f"starting worker {name}")
            command = [sys.executable, __file__, "--role", "worker", "--spec", spec]
            try:
                workers[name] = (Worker(command, {**os.environ, **variables}), forward)
            except RuntimeError as error:
                failures[name, "all"] = f"worker failed: {error}"
    if args.jax_python:
        log("starting the JAX worker")
        env = {
            **os.environ,
            "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
        }
        spec = json.dumps({"members": args.members, "shapes": shapes})
        try:
            workers["jax.jit einsum (XLA CPU)"] = (
                Worker([args.jax_python, "-c", JAX_WORKER, spec], env),
                shapes,
            )
        except RuntimeError as error:
            failures["jax.jit einsum (XLA CPU)", "all"] = f"worker failed: {error}"
    versions = {}
    for name, (process, worker_shapes) in workers.items():
        ready = process.ready
        versions[name] = ready["info"]
        for s in worker_shapes:
            errors[name, key(*s)] = ready["errors"][key(*s)]
            n = max(1, min(200, round(args.block_ms / 1e3 / max(ready["estimate"][key(*s)], 1e-6))))
            cells[name, key(*s)] = (
                lambda process=process, k=key(*s), n=n: process.block(k, n),
                n,
            )

    fma = compile_c(FMA_C, scratch, "fma", ["-mavx2", "-mfma"])
    if fma is not None:
        loop = ctypes.CDLL(str(fma)).fma_loop
        loop.argtypes, loop.restype = [ctypes.c_long], ctypes.c_float
        iterations = 50_000  # about 0.1 ms a call
        calls = max(1, round(args.block_ms / 1e3 / timed_block(lambda: loop(iterations), 1)[0]))
        cells["FMA loop", "ceiling"] = (
            lambda: timed_block(lambda: loop(iterations), calls),
            calls,
        )
        flops["ceiling"] = FMA_FLOP * iterations

    # interleaved rounds: every cell once per round, the order rotated by one cell each round
    order = list(cells)
    times = {cell: [] for cell in order}
    graphs = torch._dynamo.utils.counters["stats"]["unique_graphs"]
    log(f"{len(order)} cells, {args.rounds} rounds")
    for round_index in range(args.rounds):
        shift = round_index % len(order)
        for cell in order[shift:] + order[:shift]:
            block, n = cells[cell]
            cpu, wall, best = block()
            times[cell].append((cpu / n, wall / n, best))
        log(f"round {round_index + 1}/{args.rounds} done, load {load_average()}")
    notes["recompiled"] = torch._dynamo.utils.counters["stats"]["unique_graphs"] - graphs
    notes["no_flops"] = no_flops
    for process, _ in workers.values():
        process.close()
    shutil.rmtree(scratch, ignore_errors=True)
    load_after = load_average()

    timed = {cell: values[1:] for cell, values in times.items()}  # the first round dropped
    ceiling = None
    if ("FMA loop", "ceiling") in timed:
        fma = timed["FMA loop", "ceiling"]
        ceiling = (
            statistics.median(flops["ceiling"] / cpu / 1e9 for cpu, _, _ in fma),
            max(flops["ceiling"] / best / 1e9 for _, _, best in fma),
        )
    write_report(
        args,
        shapes,
        timed,
        errors,
        failures,
        notes,
        versions,
        flops,
        ceiling,
        (load_before, load_after),
    )


def write_report(args, shapes, timed, errors, failures, notes, versions, flops, ceiling, loads):
    model, family, isa = cpu_header()
    command = "OMP_NUM_THREADS=1 python benchmark/gemm_routes.py" + (
        " --jax-python JAXVENV/bin/python" if args.jax_python else ""
    )
    if args.out != Args.out:
        command += f" --out {args.out}"
    routes = [name for name in dict.fromkeys(name for name, _ in timed) if name != "FMA loop"]
    jax_version = next((v["version"] for v in versions.values() if "version" in v), None)
    lines = [
        "# Float32 matrix-product routes for the critic ensemble, one CPU thread",
        "",
        f"`{command}`",
        "",
        f"- CPU: {model} ({family}), {os.cpu_count()} CPUs; ISA flags in /proc/cpuinfo: {isa}",
        f"- torch {torch.__version__}: " + "; ".join(torch_config_lines()),
        f"- numpy {np.__version__} with {numpy_blas()}"
        + (
            f"; {jax_version} (its own venv)" if jax_version else "; jax: not run (no --jax-python)"
        ),
        f"- load average (1, 5, 15 min) before: {loads[0]}; after: {loads[1]}",
        f"- {args.members} members; {args.rounds} interleaved rounds, the first dropped; blocks of about "
        f"{args.block_ms:.0f} ms of CPU time",
    ]
    if ceiling is not None:
        lines.append(
            "- the core's float32 ceiling, an FMA loop (12 chains of 8-wide `vfmadd132ps`, 0.1 ms a call): "
            f"{ceiling[0]:.1f} GFLOP/s per CPU-second (median over rounds), {ceiling[1]:.1f} GFLOP/s in its "
            "fastest call"
        )
    lines += [
        "",
        "ms: CPU time of the process per call, median over rounds; GFLOP/s from it. Best-call GFLOP/s: from the "
        "fastest single call's wall time over all rounds (a call that ran uninterrupted, where calls are shorter "
        "than the scheduler's time slice; not for the 100 ms products). x bmm: the route's CPU time over "
        "torch.bmm's in the same round, median [min-max]; below 1 is faster. Wall ms: median wall time per call "
        "(it also holds the time the process waited for a core). Error: max |C - C64| / max |C64| against "
        f"float64; float32 rounding gives 1e-7 to 1e-6, and the summary counts a route below {FLOAT32_LEVEL:.0e} "
        "as float32.",
        "",
        "## Fastest float32 route per product",
        "",
        "| rows B | width | product | torch.bmm ms (GFLOP/s) | fastest float32 route | its ms (GFLOP/s) | x bmm "
        "| its error |",
        "|-|-|-|-|-|-|-|-|",
    ]
    ratios = {}
    for name, k in timed:
        if name == "FMA loop" or (BASELINE, k) not in timed:
            continue
        ratios[name, k] = [
            mine[0] / base[0] for mine, base in zip(timed[name, k], timed[BASELINE, k])
        ]
    cpu_ms = {
        cell: statistics.median(c for c, _, _ in values) * 1e3 for cell, values in timed.items()
    }
    for product, batch, width in shapes:
        k = f"{product} {batch} {width}"
        candidates = [
            (statistics.median(ratios[name, k]), name)
            for name in routes
            if (name, k) in ratios
            and errors[name, k] is not None
            and errors[name, k] < FLOAT32_LEVEL
        ]
        if not candidates:
            continue
        _, best = min(candidates)
        rate = "{:.3f} ({:.0f})".format
        base_ms, best_ms = cpu_ms[BASELINE, k], cpu_ms[best, k]
        lines.append(
            f"| {batch} | {width} | {PRODUCT_NAMES[product]} | {rate(base_ms, flops[k] / base_ms / 1e6)} | "
            f"{best} | {rate(best_ms, flops[k] / best_ms / 1e6)} | {median_range(ratios[best, k])} | "
            f"{errors[best, k]:.1e} |"
        )
    for batch in args.batches:
        for width in args.widths:
            gflop = 2 * args.members * batch * width * width / 1e9
            lines += [
                "",
                f"## {args.members} x [{batch}, {width}] @ [{width}, {width}] ({gflop:.3f} GFLOP per product)",
                "",
                "| route | product | ms | GFLOP/s | best-call GFLOP/s | x bmm | wall ms | error |",
                "|-|-|-|-|-|-|-|-|",
            ]
            for name in routes:
                for product in PRODUCTS:
                    k = f"{product} {batch} {width}"
                    if (name, k) in failures:
                        message = failures[name, k]
                        lines.append(
                            f"| {name} | {PRODUCT_NAMES[product]} | fails: {message} | | | | | |"
                        )
                    if (name, k) not in timed:
                        continue
                    wall = statistics.median(w for _, w, _ in timed[name, k])
                    best = min(b for _, _, b in timed[name, k])
                    error = "-" if errors[name, k] is None else f"{errors[name, k]:.1e}"
                    rates = (
                        f"{flops[k] / cpu_ms[name, k] / 1e6:.1f} | {flops[k] / best / 1e9:.1f}"
                        if name not in notes["no_flops"]
                        else "- | -"
                    )
                    lines.append(
                        f"| {name} | {PRODUCT_NAMES[product]} | {cpu_ms[name, k]:.3f} | {rates} | "
                        f"{median_range(ratios[name, k])} | {wall * 1e3:.3f} | {error} |"
                    )
    lines += ["", "## Routes", ""]
    for name, make in {**IN_PROCESS}.items():
        lines.append(f"- {name}: {' '.join(make.__doc__.split())}")
    for name, (mode, backends, products) in INDUCTOR.items() if args.inductor else ():
        kernels = notes.get(name, {})
        chosen = ", ".join(f"{p} {b}x{w}: {kernel}" for (p, b, w), kernel in kernels.items())
        lines.append(
            f"- {name}: `torch.compile` with the options of mode {mode!r}"
            + (f" and `max_autotune_gemm_backends={backends!r}`" if backends else "")
            + ", the FX graph cache off, on the function of the torch.bmm route; the GEMM in its "
            + f"generated code (product rows width): {chosen or 'none'}"
        )
    for name, variables in MKL_ENV.items() if args.mkl_env else ():
        code = versions.get(name, {}).get("mkl_dispatch")
        shown = ", ".join(
            f"`{k}={v}`" if v else f"`{k}=` a library of `{FAKE_INTEL_C.strip()}`"
            for k, v in variables.items()
        )
        lines.append(
            f"- {name}: torch.bmm in a process started with {shown or 'no extra variable'}; MKL's "
            f"internal dispatch code there (`mkl_serv_cpu_detect()`, undocumented): {code}"
        )
    if args.jax_python:
        lines.append(
            "- jax.jit einsum (XLA CPU): `jax.jit(jnp.einsum)` (plus the bias for the forward) in a process of "
            "its own, XLA_FLAGS `--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`"
        )
    lines.append(f"- this process: MKL's dispatch code {mkl_dispatch()}")
    if args.inductor:
        lines.append(
            f"- torch.compile graphs compiled during the timed rounds: {notes['recompiled']}"
        )
    lines += ["", "## Which library runs a float32 torch.bmm", ""]
    lines += [
        "| `torch.backends.mkldnn.matmul.fp32_precision` | library (MKL_VERBOSE, ONEDNN_VERBOSE) |",
        "|-|-|",
    ]
    lines += [f"| {setting} | {library} |" for setting, library in fp32_precision_check()]
    not_run = [f"- {name}: {message}" for (name, k), message in failures.items() if k == "all"]
    if not_run:
        lines += ["", "## Not run", "", *not_run]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    parsed = tyro.cli(Args)
    worker(parsed) if parsed.role == "worker" else main(parsed)
