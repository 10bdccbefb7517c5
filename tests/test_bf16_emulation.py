"""benchmark/bf16_emulated.py: bfloat16 products computed in float32 on any CPU, for the bf16 learning check."""

import importlib.util
import subprocess
import sys

import pytest
import torch
from conftest import REPO, explore, read_scalars
from test_explore_baseline import Settings, fake_batch
from torch.utils._python_dispatch import TorchDispatchMode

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


NATIVE_BF16 = torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()


@pytest.mark.skipif(
    not NATIVE_BF16, reason="this CPU has no bfloat16 products in oneDNN (avx512_bf16, AMX)"
)
def test_the_emulation_computes_what_matmul_precision_bf16_computes():
    """Where oneDNN has bfloat16 products, --matmul-precision bf16 (float32 matmul precision "medium") gives them."""
    torch.manual_seed(1)
    a, b = torch.randn(4, 128, 256), torch.randn(4, 256, 64)
    before = torch.get_float32_matmul_precision()
    try:
        torch.set_float32_matmul_precision("medium")
        native = torch.bmm(a, b)
    finally:
        torch.set_float32_matmul_precision(before)
    assert relative_error(native, bf16.Bf16Bmm.apply(a, b).double()) < 1e-5


class ProductOperands(TorchDispatchMode):
    """Counts the matrix products (forward and backward) and those with a float32 operand that is no bfloat16 value."""

    PRODUCTS = (torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default)

    def __init__(self):
        super().__init__()
        self.products, self.unrounded = 0, 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in self.PRODUCTS:
            operands = (
                args[1:3] if func is torch.ops.aten.addmm.default else args[:2]
            )  # addmm's first is the bias
            self.products += 1
            self.unrounded += any(not torch.equal(x, bf16.to_bf16(x)) for x in operands)
        return func(*args, **(kwargs or {}))


def one_explore_update():
    """An RLPD update, an RND step and a reward-model update of explore_baseline.py, on random data."""
    torch.manual_seed(0)
    agent = explore.RLPDAgent(5, 3, 16, Settings.num_qs, 0.1)
    explore.rlpd_update(agent, agent.make_optimizers(Settings), fake_batch(24), Settings)
    rnd = explore.RND(5, 3, 16, 2.0)
    rnd.error(torch.randn(8, 5), torch.rand(8, 3)).mean().backward()
    reward_model = explore.RewardModel(5, 3, 16)
    optimizer = torch.optim.Adam(reward_model.parameters())
    explore.update_reward_model(reward_model, optimizer, fake_batch(8), 2)


def test_every_product_of_an_explore_update_multiplies_bfloat16_values(monkeypatch):
    with ProductOperands() as plain:
        one_explore_update()
    assert plain.unrounded > 0  # the check sees float32 operands
    monkeypatch.setattr(torch, "bmm", bf16.bf16_bmm)
    monkeypatch.setattr(torch.nn.functional, "linear", bf16.bf16_linear)
    with ProductOperands() as emulated:
        one_explore_update()
    # no product the wrapper misses: every operand of every forward and backward product is a bfloat16 value
    assert emulated.products >= plain.products > 0 and emulated.unrounded == 0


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
    "argv, message",
    [
        ([], "name one script"),
        (["--env", "pointmaze-tiny-v0"], "name one script"),
        (["supe.py", "hilp_offline.py"], "name one script"),
        (["explore_baseline.py"], "pass --compile no"),
        (["explore_baseline.py", "--compile", "auto"], "pass --compile no"),
    ],
)
def test_it_refuses_arguments_it_cannot_run_as_asked(argv, message, tmp_path):
    wrapper = [sys.executable, str(REPO / "benchmark" / "bf16_emulated.py")]
    result = subprocess.run([*wrapper, *argv], cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 2 and result.stderr.startswith(f"error: {message}")
    assert "Traceback" not in result.stderr and list(tmp_path.iterdir()) == []
