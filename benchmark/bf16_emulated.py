"""Run a method script with every matrix product of its networks rounded as bfloat16 products are, on any CPU.

`--matmul-precision bf16` asks oneDNN for bfloat16 products of float32 tensors: each operand is rounded to bfloat16
(round to nearest even) and the products are summed in float32. Only CPUs with avx512_bf16 or AMX do that, so on
any other CPU the flag leaves the run in float32. This wrapper computes the same numbers everywhere, at float32
speed: it rounds both operands of every product to bfloat16 and multiplies them in float32. A product of two
bfloat16 numbers (8 significant bits each) is exact in float32 (24 bits), so only the order of the float32 sums
differs from a native bfloat16 kernel. The backward pass rounds the same way: the incoming gradient and the saved
operands are rounded before each of its two products, as oneDNN's backward kernels do.

It replaces `torch.bmm` (the critic ensembles) and `torch.nn.functional.linear` (every `nn.Linear`), the only
products of explore_baseline.py's networks, then runs the script as `python SCRIPT FLAGS` would. The GRUs of the
skill scripts' VAE are not covered, so use it on explore_baseline.py: benchmark/bf16_check.sh does.

    python benchmark/bf16_emulated.py explore_baseline.py --env pointmaze-medium-v2-2 --compile no ...

It needs `--compile no` and refuses to run without it: Inductor removes a float32 -> bfloat16 -> float32 round trip,
so a compiled run would compute in float32 while this wrapper claimed otherwise.
"""

import runpy
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = ("explore_baseline.py", "supe.py", "online_traj_skill.py", "hilp_offline.py")
float32_bmm, float32_linear = torch.bmm, F.linear
products = {"bmm": 0, "linear": 0}  # calls made, for the line printed at exit


def to_bf16(tensor):
    """The float32 tensor rounded to the nearest bfloat16 value (ties to even), kept in float32."""
    return tensor.to(torch.bfloat16).to(tensor.dtype)


class Bf16Bmm(torch.autograd.Function):
    """a @ b per batch member with both operands rounded; the gradients' products rounded alike."""

    @staticmethod
    def forward(ctx, a, b):
        a, b = to_bf16(a), to_bf16(b)
        ctx.save_for_backward(a, b)
        return float32_bmm(a, b)

    @staticmethod
    def backward(ctx, grad):
        a, b = ctx.saved_tensors
        grad = to_bf16(grad)
        grad_a = float32_bmm(grad, b.transpose(1, 2)) if ctx.needs_input_grad[0] else None
        grad_b = float32_bmm(a.transpose(1, 2), grad) if ctx.needs_input_grad[1] else None
        return grad_a, grad_b


class Bf16Linear(torch.autograd.Function):
    """x @ W.T over the last dimension of x, with both operands rounded (the bias is added after, in float32)."""

    @staticmethod
    def forward(ctx, x, weight):
        rows = to_bf16(x.reshape(-1, x.shape[-1]))
        weight = to_bf16(weight)
        ctx.save_for_backward(rows, weight)
        ctx.input_shape = x.shape
        return (rows @ weight.T).reshape(*x.shape[:-1], weight.shape[0])

    @staticmethod
    def backward(ctx, grad):
        rows, weight = ctx.saved_tensors
        grad = to_bf16(grad.reshape(-1, grad.shape[-1]))
        grad_x = (grad @ weight).reshape(ctx.input_shape) if ctx.needs_input_grad[0] else None
        return grad_x, grad.T @ rows if ctx.needs_input_grad[1] else None


def bf16_bmm(a, b):
    if a.dtype != torch.float32:
        return float32_bmm(a, b)
    products["bmm"] += 1
    return Bf16Bmm.apply(a, b)


def bf16_linear(x, weight, bias=None):
    if x.dtype != torch.float32:
        return float32_linear(x, weight, bias)
    products["linear"] += 1
    y = Bf16Linear.apply(x, weight)
    return y if bias is None else y + bias


def emulate_bf16_products():
    """From here on, every float32 torch.bmm and F.linear in this process rounds its operands to bfloat16."""
    torch.bmm, F.linear = bf16_bmm, bf16_linear


def main():
    # the script may stand anywhere among the flags: tools/benchmark.py puts --env and --seed first
    named = [arg for arg in sys.argv[1:] if arg in SCRIPTS]
    if len(named) != 1:
        scripts = ", ".join(SCRIPTS)
        print(f"error: name one script to run ({scripts}) among the arguments", file=sys.stderr)
        sys.exit(2)
    script, flags = str(REPO / named[0]), [arg for arg in sys.argv[1:] if arg != named[0]]
    # Inductor drops a float32 -> bfloat16 -> float32 round trip: compiled, the run would be float32 again
    compile_values = [value for flag, value in zip(flags, flags[1:]) if flag == "--compile"]
    compile_values += [flag.split("=", 1)[1] for flag in flags if flag.startswith("--compile=")]
    if compile_values != ["no"]:
        why = "Inductor removes the casts, so compiled products would not be rounded"
        print(f"error: pass --compile no once: {why}", file=sys.stderr)
        sys.exit(2)
    emulate_bf16_products()
    print(f"bf16 emulation: every torch.bmm and F.linear of {named[0]} rounds its operands")
    sys.argv = [script, *flags]  # the script parses its own flags
    sys.path.insert(0, str(REPO))  # the task and run modules, as `python SCRIPT` finds them
    runpy.run_path(script, run_name="__main__")
    counts = f"{products['bmm']:,} bmm and {products['linear']:,} linear calls"
    print(f"bf16 emulation: {counts} rounded their operands")


if __name__ == "__main__":
    main()
