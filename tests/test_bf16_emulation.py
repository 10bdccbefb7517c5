"""benchmark/bf16_emulated.py: bfloat16 products computed in float32 on any CPU, for the bf16 learning check."""

import importlib.util
import subprocess
import sys

import pytest
import torch
from conftest import REPO, read_scalars

spec = importlib.util.spec_from_file_location("bf16", REPO / "benchmark" / "bf16_emulated.py")
bf16 = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bf16)


def relative_error(value, reference):
    return ((value.double() - reference).abs().max() / reference.abs().max()).item()


def rounded(*tensors):
    """The tensors rounded to bfloat16, in float64: their products are the emulation's, summed exactly."""
    return [bf16.to_bf16(tensor.detach()).double() for tensor in tensors]


def test_the_products_and_their_gradients_are_those_of_rounded_operands():
    torch.manual_seed(0)
    a = torch.randn(10, 256, 64, requires_grad=True)
    b = torch.randn(10, 64, 32, requires_grad=True)
    y = bf16.Bf16Bmm.apply(a, b)
    grad = torch.randn_like(y)
    y.backward(grad)
    ra, rb, rgrad = rounded(a, b, grad)
    assert relative_error(y, ra @ rb) < 1e-6
    assert relative_error(a.grad, rgrad @ rb.transpose(1, 2)) < 1e-6
    assert relative_error(b.grad, ra.transpose(1, 2) @ rgrad) < 1e-6
    # and they are not float32's: rounding the operands moves a product by about 1e-3 of its scale
    assert relative_error(y, a.detach().double() @ b.detach().double()) > 1e-4

    x = torch.randn(5, 7, 64, requires_grad=True)
    layer = torch.nn.Linear(64, 16)
    y = bf16.bf16_linear(x, layer.weight, layer.bias)
    grad = torch.randn_like(y)
    y.backward(grad)
    rx, rw, rgrad = rounded(x, layer.weight, grad)
    assert relative_error(y, rx @ rw.T + layer.bias.double()) < 1e-6
    assert relative_error(x.grad, rgrad @ rw) < 1e-6
    assert relative_error(layer.weight.grad, torch.einsum("bto,bti->oi", rgrad, rx)) < 1e-6
    assert relative_error(layer.bias.grad, grad.double().sum((0, 1))) < 1e-6  # a sum, no product
    # one observation (acting) keeps its shape
    assert bf16.bf16_linear(torch.randn(64), layer.weight, layer.bias).shape == (16,)


def test_the_emulation_agrees_with_torchs_own_bfloat16_products():
    torch.manual_seed(1)
    a, b = torch.randn(4, 128, 256), torch.randn(4, 256, 64)
    emulated = bf16.Bf16Bmm.apply(a, b)
    # torch's bfloat16 bmm sums in float32 too, then rounds its output to bfloat16: within an output rounding
    native_output = torch.bmm(a.bfloat16(), b.bfloat16()).float()
    assert ((emulated - native_output).abs() <= 2**-8 * emulated.abs() + 1e-6).all()
    # where oneDNN computes float32 products in bfloat16 (what --matmul-precision bf16 asks for), the same numbers
    if torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported():
        before = torch.get_float32_matmul_precision()
        try:
            torch.set_float32_matmul_precision("medium")
            native = torch.bmm(a, b)
        finally:
            torch.set_float32_matmul_precision(before)
        assert relative_error(native, emulated.double()) < 1e-5


TINY = ("--total-timesteps 200 --learning-starts 100 --batch-size 16 --hidden-dim 16 --utd-ratio 1 --num-qs 2 "
        "--eval-frequency 100 --eval-episodes 1 --offline-ratio 0 --no-rnd-offline --compile no")  # fmt: skip


def test_a_sweep_runs_a_script_through_the_emulation(tmp_path):
    out = tmp_path / "sweep"
    command = [sys.executable, str(REPO / "tools" / "benchmark.py"), "--out", str(out), "--tasks",
               "pointmaze-tiny-v0", "--seeds", "1", f"--extra={TINY}", "--methods", "float32=explore_baseline.py",
               "bf16=benchmark/bf16_emulated.py explore_baseline.py"]  # fmt: skip
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    folders = {
        method: out / method / "pointmaze-tiny-v0" / "seed1" for method in ("float32", "bf16")
    }
    log = (folders["bf16"] / "log.txt").read_text()
    counts = log.split("bf16 emulation: ")[-1].split()
    assert int(counts[0].replace(",", "")) > 0 and int(counts[3].replace(",", "")) > 0, log[-2000:]
    losses = {}
    for method, folder in folders.items():
        (run,) = (folder / "runs").iterdir()
        losses[method] = read_scalars(run)["losses/qf_loss"]
    # the same seed and the same random-action warm-up: only the rounded products tell the runs apart
    assert len(losses["bf16"]) == len(losses["float32"]) > 0
    assert losses["bf16"] != losses["float32"]


@pytest.mark.parametrize(
    "argv", [[], ["--env", "pointmaze-tiny-v0"], ["supe.py", "hilp_offline.py"]]
)
def test_it_refuses_arguments_that_name_no_script_or_two(argv, tmp_path):
    wrapper = [sys.executable, str(REPO / "benchmark" / "bf16_emulated.py")]
    result = subprocess.run([*wrapper, *argv], cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 2 and result.stderr.startswith("error: name one script")
    assert "Traceback" not in result.stderr and list(tmp_path.iterdir()) == []
