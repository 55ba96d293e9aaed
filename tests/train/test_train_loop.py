"""The training loop: learning on a fixed batch, resume = uninterrupted, non-finite loss stops."""

import hashlib
import json
import math

import pytest
import torch

from mvitac.errors import NonFiniteLossError
from mvitac.model.backbones import TinyCNN
from mvitac.model.loss import mvitac_loss
from mvitac.model.momentum import update_momentum
from mvitac.model.network import MViTac, build_mvitac
from mvitac.train import loop, train
from mvitac.train.checkpoint import load_checkpoint, model_state
from mvitac.train.schedules import lr_at
from train_helpers import tiny_config, write_shards

pytestmark = pytest.mark.usefixtures("single_thread")


def test_steps_on_a_fixed_batch_lower_the_loss_and_aligned_beats_shuffled():
    torch.manual_seed(0)
    model = MViTac(TinyCNN(3), TinyCNN(3), projection_dim=16)
    g = torch.Generator().manual_seed(1)
    scene = torch.randn(8, 3, 24, 24, generator=g)
    views = [scene + 0.05 * torch.randn(scene.shape, generator=g) for _ in range(4)]
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=3e-3,
                                 eps=1e-7)
    losses = []
    for _ in range(25):
        optimizer.zero_grad()
        loss = mvitac_loss(model(*views), temperature=0.2)["loss"]
        loss.backward()
        optimizer.step()
        update_momentum(model.momentum_pairs, 0.9)
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0]
    with torch.no_grad():
        aligned = mvitac_loss(model(*views), "inter", 0.2)["loss"].item()
        shift = torch.roll(torch.arange(8), 3)
        shuffled = mvitac_loss(model(views[0], views[1], views[2][shift], views[3][shift]),
                               "inter", 0.2)["loss"].item()
    assert aligned < shuffled


def test_lr_schedule_warmup_then_cosine():
    assert lr_at(0, 10, 1.0, "cosine", 2) == pytest.approx(0.5)
    assert lr_at(1, 10, 1.0, "cosine", 2) == pytest.approx(1.0)
    assert lr_at(2, 10, 1.0, "cosine", 2) == pytest.approx(1.0)
    assert lr_at(6, 10, 1.0, "cosine", 2) == pytest.approx(0.5)
    assert lr_at(7, 10, 1.0, "constant", 2) == 1.0


REAL_TRAIN_STEP = loop.train_step


def test_epochs_become_steps_over_the_global_batch():
    config = tiny_config("unused", [], steps=None, batch_size=4)
    config.run.epochs = 1.5
    assert loop.total_steps(config, dataset_samples=20, world_size=2) == 4  # ceil(30 / 8)
    config.run.epochs = None
    with pytest.raises(loop.ConfigError, match="--steps or --epochs"):
        loop.total_steps(config, 20, 1)
    config.run.epochs = 1
    with pytest.raises(loop.ConfigError, match="URLs"):
        loop.total_steps(config, None, 1)


class Interrupt(Exception):
    pass


def record_batches(monkeypatch, seen, stop_after=None):
    """Wrap the real train_step: note a digest of every batch; optionally crash after N steps."""
    real = REAL_TRAIN_STEP

    def step(engine, optimizer, batch, config, device):
        if stop_after is not None and len(seen) == stop_after:
            raise Interrupt
        seen.append(hashlib.sha256(b"".join(v.numpy().tobytes() for v in batch)).hexdigest())
        return real(engine, optimizer, batch, config, device)

    monkeypatch.setattr(loop, "train_step", step)


@pytest.mark.parametrize("augment_on", ["workers", "device"])
def test_resume_after_interruption_equals_the_uninterrupted_run(tmp_path, monkeypatch, augment_on):
    shards = write_shards(tmp_path / "shards", "tag", samples=20, shards=3)
    settings = dict(steps=6, checkpoint_every=3)

    straight = []
    record_batches(monkeypatch, straight)
    config = tiny_config(tmp_path / "full", shards, **settings)
    config.data.augment_on = augment_on
    full = train(config)

    interrupted = []
    record_batches(monkeypatch, interrupted, stop_after=4)  # dies in the second segment
    config = tiny_config(tmp_path / "split", shards, **settings)
    config.data.augment_on = augment_on
    with pytest.raises(Interrupt):
        train(config)
    assert load_checkpoint(tmp_path / "split" / "checkpoint.pt")["step"] == 3
    resumed = interrupted[:3]
    record_batches(monkeypatch, resumed)
    train(config, resume=True)

    assert resumed == straight and len(set(straight)) == 6  # the same data, in the same order
    a, b = load_checkpoint(full.checkpoint), load_checkpoint(tmp_path / "split" / "checkpoint.pt")
    assert a["step"] == b["step"] == 6
    state_a, state_b = model_state(a), model_state(b)
    assert state_a.keys() == state_b.keys()
    for key in state_a:  # online and momentum weights
        torch.testing.assert_close(state_a[key], state_b[key], rtol=1e-6, atol=1e-7)
    for pa, pb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        torch.testing.assert_close(pa["exp_avg_sq"], pb["exp_avg_sq"], rtol=1e-6, atol=1e-9)
    steps = [json.loads(line)["step"] for line in (tmp_path / "split" / "metrics.jsonl").open()]
    assert steps == [1, 2, 3, 4, 5, 6]  # the crashed run's step-4 record was not kept twice


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    shards = write_shards(tmp_path / "shards", "calandra", samples=12, shards=2)
    calls = []
    real = loop.mvitac_loss

    def poisoned(*args, **kwargs):
        terms = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 3:
            terms["vt"] = terms["vt"] * math.nan
            terms["loss"] = terms["loss"] + terms["vt"]
        return terms

    monkeypatch.setattr(loop, "mvitac_loss", poisoned)
    config = tiny_config(tmp_path / "run", shards, steps=5, checkpoint_every=2)
    with pytest.raises(NonFiniteLossError) as info:
        train(config)
    message = str(info.value)
    assert "step 3" in message and "vt nan" in message and "(step 2) is kept" in message
    saved = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert saved["step"] == 2
    assert all(torch.isfinite(v).all() for v in model_state(saved).values() if v.is_floating_point())
    assert not (tmp_path / "run" / "encoders.pt").exists()
    steps = [json.loads(line)["step"] for line in (tmp_path / "run" / "metrics.jsonl").open()]
    assert steps == [1, 2]


def test_a_second_run_into_the_same_folder_is_refused(tmp_path):
    shards = write_shards(tmp_path / "shards", "tag", samples=8, shards=1)
    config = tiny_config(tmp_path / "run", shards, steps=1)
    train(config)
    with pytest.raises(loop.ConfigError, match="--resume"):
        train(config)


def test_same_shards_and_seed_give_byte_identical_encoders(tmp_path):
    shards = write_shards(tmp_path / "shards", "calandra", samples=12, shards=2)
    first = train(tiny_config(tmp_path / "a", shards, steps=2))
    second = train(tiny_config(tmp_path / "b", shards, steps=2))
    other = train(tiny_config(tmp_path / "c", shards, steps=2, seed=1))
    assert first.encoders.read_bytes() == second.encoders.read_bytes()
    assert first.encoders.read_bytes() != other.encoders.read_bytes()


def test_trainer_applies_the_ema_once_per_step_to_every_momentum_parameter(tmp_path):
    shards = write_shards(tmp_path / "shards", "tag", samples=8, shards=1)
    config = tiny_config(tmp_path / "run", shards, steps=1)
    config.optim.momentum = 0.9
    train(config)
    saved = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    torch.manual_seed(config.run.seed)  # the trainer's initial weights, rebuilt independently
    initial = build_mvitac("tiny", "random", 3, "mvitac", projection_dim=16).state_dict()
    assert len(saved["momentum"]) == len(saved["online"]) > 0
    for key, value in saved["momentum"].items():
        online_key = key.replace("_momentum.", ".", 1)
        assert not torch.equal(saved["online"][online_key], initial[online_key])  # it trained
        expected = 0.9 * initial[key] + 0.1 * saved["online"][online_key]
        torch.testing.assert_close(value, expected, rtol=0, atol=1e-7)


def test_config_round_trips_through_a_checkpoint_dict():
    config = tiny_config("out", ["a.tar"], steps=7)
    config.optim.betas = (0.8, 0.99)
    again = loop.TrainConfig.from_dict(config.to_dict())
    assert again == config
    with pytest.raises(ValueError, match="unknown config keys optim.nesterov"):
        loop.TrainConfig.from_dict({**config.to_dict(), "optim": {"lr": 1, "nesterov": True}})
