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
