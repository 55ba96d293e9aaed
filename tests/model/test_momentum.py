"""Momentum copies: exact at init, never given gradients, every pair moved by exactly the EMA rule."""

import math

import pytest
import torch

from mvitac.model.backbones import TinyCNN
from mvitac.model.loss import mvitac_loss
from mvitac.model.momentum import update_momentum
from mvitac.model.network import MViTac
from mvitac.train.schedules import momentum_at

pytestmark = pytest.mark.usefixtures("single_thread")


def tiny_model(objective="mvitac"):
    torch.manual_seed(0)
    return MViTac(TinyCNN(3), TinyCNN(6), objective=objective, projection_dim=16)


def batch(seed=0, n=4, size=24):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(n, 3, size, size, generator=g), torch.randn(n, 3, size, size, generator=g),
            torch.randn(n, 6, size, size, generator=g), torch.randn(n, 6, size, size, generator=g))


def test_pairs_cover_every_momentum_module_and_start_as_exact_copies():
    model = tiny_model()
    pairs = model.momentum_pairs
    assert len(pairs) == 6  # 2 backbones + 4 heads
    momentum_params = {id(p) for _, m in pairs for p in m.parameters()}
    online_params = {id(p) for o, _ in pairs for p in o.parameters()}
    assert momentum_params == {id(p) for p in model.vision_momentum.parameters()} | \
        {id(p) for p in model.tactile_momentum.parameters()}
    assert online_params == {id(p) for p in model.vision.parameters()} | \
        {id(p) for p in model.tactile.parameters()}
    for online, momentum in pairs:
        assert online is not momentum
        for o, m in zip(online.parameters(), momentum.parameters()):
            assert o is not m and torch.equal(o, m)
            assert not m.requires_grad


@pytest.mark.parametrize("m", [0.99, 0.5])
def test_one_step_moves_every_pair_by_the_ema_rule_and_no_gradient_reaches_momentum(m):
    model = tiny_model()
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    # make online and momentum differ first, so the rule is tested on distinct values
    for step in range(2):
        optimizer.zero_grad()
        mvitac_loss(model(*batch(step)))["loss"].backward()
        for p in list(model.vision_momentum.parameters()) + list(model.tactile_momentum.parameters()):
            assert p.grad is None
        optimizer.step()
        before = [[p.clone() for p in mom.parameters()] for _, mom in model.momentum_pairs]
        update_momentum(model.momentum_pairs, m)
    for (online, momentum), old in zip(model.momentum_pairs, before):
        for o, new, prev in zip(online.parameters(), momentum.parameters(), old):
            expected = m * prev + (1 - m) * o.detach()
            torch.testing.assert_close(new, expected, rtol=0, atol=1e-7)
            assert not torch.equal(new, prev)  # moved: the inter heads too


def test_unused_heads_are_frozen_but_still_tracked():
    model = tiny_model("inter")
    assert not any(p.requires_grad for p in model.vision.intra.parameters())
    assert all(p.requires_grad for p in model.vision.inter.parameters())
    emb = model(*batch())
    assert emb.vision_intra_q is None and emb.tactile_intra_k is None
    assert len(model.momentum_pairs) == 6


def test_mismatched_pair_is_refused():
    with pytest.raises(ValueError):
        update_momentum([(torch.nn.Linear(3, 4), torch.nn.Linear(4, 4))], 0.9)


def test_momentum_schedule():
    assert momentum_at(50, 100, 0.99, "constant") == 0.99
    assert momentum_at(0, 100, 0.99, "cosine") == pytest.approx(0.99)
    assert momentum_at(50, 100, 0.99, "cosine") == pytest.approx((0.99 + 1) / 2)
    assert momentum_at(100, 100, 0.99, "cosine") == pytest.approx(1.0)
    values = [momentum_at(s, 10, 0.9, "cosine") for s in range(11)]
    assert values == sorted(values)
    assert math.isclose(values[0], 0.9)
    with pytest.raises(ValueError):
        momentum_at(0, 10, 0.9, "linear")
