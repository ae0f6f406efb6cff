import math

import pytest
import torch

from posenet.models.optimization import build_optimizer, build_scheduler


def _rates(name: str, total: int, warmup: int = 0) -> list[float]:
    optimizer = build_optimizer([torch.nn.Parameter(torch.zeros(1))], "adam", lr=2.0)
    schedule = build_scheduler(optimizer, name, total, warmup)
    rates = []
    for _ in range(total + 1):
        rates.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        schedule.step()
    return rates


def test_cosine_schedule_values():
    rates = _rates("cosine", 100)
    assert rates[0] == pytest.approx(2.0)
    assert rates[50] == pytest.approx(1.0)
    assert rates[25] == pytest.approx(1.0 + math.cos(math.pi / 4))
    assert rates[100] == pytest.approx(0.0, abs=1e-12)


def test_warmup_then_constant():
    rates = _rates("constant", 10, warmup=4)
    assert rates[:5] == pytest.approx([0.5, 1.0, 1.5, 2.0, 2.0])
    assert rates[-1] == pytest.approx(2.0)


def test_bad_names_and_lengths():
    parameters = [torch.nn.Parameter(torch.zeros(1))]
    with pytest.raises(ValueError, match="adamw"):
        build_optimizer(parameters, "sgd")
    with pytest.raises(ValueError, match="lr"):
        build_optimizer(parameters, "adam", lr=0.0)
    optimizer = build_optimizer(parameters)
    with pytest.raises(ValueError, match="cosine"):
        build_scheduler(optimizer, "step", 10)
    with pytest.raises(ValueError, match="warmup_steps"):
        build_scheduler(optimizer, "cosine", 10, warmup_steps=10)


@pytest.mark.parametrize(
    "name, reference", [("adam", torch.optim.Adam), ("adamw", torch.optim.AdamW)]
)
def test_fused_optimizer_follows_torch_reference_loop(name, reference):
    # The fused kernel must take the same steps as torch's per-tensor loop (foreach=False).
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(9, 32), torch.nn.ReLU(), torch.nn.Linear(32, 6))
    twin = torch.nn.Sequential(torch.nn.Linear(9, 32), torch.nn.ReLU(), torch.nn.Linear(32, 6))
    twin.load_state_dict(model.state_dict())
    optimizer = build_optimizer(model.parameters(), name, lr=1e-2, weight_decay=1e-3)
    assert optimizer.defaults["fused"] is True
    oracle = reference(twin.parameters(), lr=1e-2, weight_decay=1e-3, foreach=False)
    x = torch.randn(64, 9, generator=torch.Generator().manual_seed(1))
    for _ in range(20):
        for net, opt in ((model, optimizer), (twin, oracle)):
            opt.zero_grad()
            net(x).square().mean().backward()
            opt.step()
    for p, q in zip(model.parameters(), twin.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)


def test_resume_from_a_non_fused_checkpoint_keeps_the_fused_kernel():
    # Checkpoints written before fusing carry fused=None in their param groups; loading one must
    # not switch the optimizer's kernel (a half-switched fused Adam fails under GradScaler).
    model = torch.nn.Linear(4, 2)
    old = torch.optim.Adam(model.parameters(), lr=1e-3, foreach=False)
    model(torch.ones(3, 4)).sum().backward()
    old.step()
    optimizer = build_optimizer(model.parameters(), "adam", lr=1e-3)
    optimizer.load_state_dict(old.state_dict())
    assert all(group["fused"] is True for group in optimizer.param_groups)
    assert optimizer.state[model.weight]["step"] == old.state[model.weight]["step"]
    optimizer.step()  # the fused kernel accepts the loaded state
    plain = build_optimizer(model.parameters(), "adam", lr=1e-3, fused=False)
    plain.load_state_dict(optimizer.state_dict())
    assert all(group["fused"] is None for group in plain.param_groups)


@pytest.mark.parametrize(
    "precision, fused", [("32-true", True), ("bf16-mixed", True), ("16-mixed", None)]
)
def test_fp16_mixed_precision_gets_the_unfused_optimizer(precision, fused):
    # GradScaler cannot clip the gradients of a fused optimizer, which unscales them itself.
    from types import SimpleNamespace

    from posenet.models.optimization import configure_optimization

    module = torch.nn.Linear(3, 3)
    module.trainer = SimpleNamespace(max_steps=10, precision=precision)
    optimizer = configure_optimization(module)["optimizer"]
    assert optimizer.defaults["fused"] is fused
