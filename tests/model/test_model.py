"""Backbones, heads, ImageNet initialisation of the 6-channel conv and the encoders file."""

import pytest
import torch
import torch.nn.functional as F
import torchvision

from mvitac.errors import EncoderLoadError, InitError
from mvitac.model import backbones
from mvitac.model import network as model_mod
from mvitac.model.backbones import TinyCNN, adapt_first_conv, build_backbone
from mvitac.model.encoders import load_encoders, save_encoders
from mvitac.model.network import MViTac, build_mvitac

pytestmark = pytest.mark.usefixtures("single_thread")


@pytest.mark.parametrize("channels", [3, 6])
def test_resnet18_backbone_gives_512_pooled_features(channels):
    net = build_backbone("resnet18", channels).eval()
    assert net(torch.randn(2, channels, 32, 32)).shape == (2, 512)


def test_heads_are_two_layer_mlps_with_unit_norm_128d_outputs():
    model = MViTac(build_backbone("resnet18", 3), build_backbone("resnet18", 6))
    head = model.vision.inter.net
    assert [type(m) for m in head] == [torch.nn.Linear, torch.nn.ReLU, torch.nn.Linear]
    assert head[0].in_features == 512 and head[2].out_features == 128
    emb = model(torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32),
                torch.randn(2, 6, 32, 32), torch.randn(2, 6, 32, 32))
    for z in (emb.vision_intra_q, emb.tactile_inter_q, emb.vision_inter_k, emb.tactile_intra_k):
        assert z.shape == (2, 128)
        torch.testing.assert_close(z.norm(dim=1), torch.ones(2))
    assert emb.vision_intra_q.requires_grad and not emb.vision_intra_k.requires_grad


def test_each_backbone_runs_once_per_view_and_heads_reuse_it():
    model = MViTac(TinyCNN(3), TinyCNN(3), projection_dim=8)
    calls = {}
    for name, module in model.named_modules():
        if name.count(".") == 1:  # e.g. vision.backbone, tactile_momentum.inter
            module.register_forward_hook(lambda m, i, o, name=name: calls.update(
                {name: calls.get(name, 0) + 1}))
    model(*[torch.randn(2, 3, 16, 16) for _ in range(4)])
    assert calls == {f"{tower}.{part}": 1 for tower in
                     ("vision", "tactile", "vision_momentum", "tactile_momentum")
                     for part in ("backbone", "intra", "inter")}


def fake_imagenet_state():
    torch.manual_seed(5)
    return torchvision.models.resnet18(weights=None).state_dict()


def test_adapt_first_conv_repeats_the_rgb_filter_per_sensor_scaled():
    state = fake_imagenet_state()
    w = state["conv1.weight"]
    adapted = adapt_first_conv(state, 6)["conv1.weight"]
    assert adapted.shape == (64, 6, 7, 7)
    torch.testing.assert_close(adapted[:, :3], w / 2)
    torch.testing.assert_close(adapted[:, 3:], w / 2)
    assert adapt_first_conv(state, 3)["conv1.weight"] is w


def test_imagenet_init_six_channels_matches_rgb_network_on_duplicated_sensors(monkeypatch):
    state = fake_imagenet_state()
    monkeypatch.setattr(backbones, "imagenet_state_dict", lambda: state)
    rgb = backbones.imagenet_backbone(3).eval()
    six = backbones.imagenet_backbone(6).eval()
    torch.testing.assert_close(rgb.conv1.weight, state["conv1.weight"])
    torch.testing.assert_close(rgb.layer4[1].conv2.weight, state["layer4.1.conv2.weight"])
    image = torch.randn(2, 3, 32, 32)
    # two identical sensors through the halved, repeated filter = one sensor through the RGB filter
    torch.testing.assert_close(six(torch.cat([image, image], 1)), rgb(image), rtol=1e-4, atol=1e-5)


def test_imagenet_weights_missing_from_cache_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    with pytest.raises(InitError) as info:
        build_mvitac("resnet18", "imagenet", 3, "mvitac")
    message = str(info.value)
    assert "\n" not in message and str(tmp_path / "checkpoints") in message
    assert "resnet18-f37072fd.pth" in message and "--init random" in message


def test_encoders_round_trip_with_weights_only(tmp_path):
    vision, tactile = build_backbone("resnet18", 3).eval(), build_backbone("resnet18", 6).eval()
    path = save_encoders(tmp_path / "encoders.pt", vision, tactile,
                         {"arch": "resnet18", "vision_channels": 3, "tactile_channels": 6,
                          "step": 7})
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"format", "meta", "vision", "tactile"}
    v2, t2, meta = load_encoders(path)
    assert meta["step"] == 7 and meta["feature_dim"] == 512
    assert not v2.training and not t2.training
    x = torch.randn(2, 6, 32, 32)
    torch.testing.assert_close(t2(x), tactile(x), rtol=0, atol=0)
    torch.testing.assert_close(v2(x[:, :3]), vision(x[:, :3]), rtol=0, atol=0)


def test_strict_loader_names_missing_and_unexpected_keys(tmp_path):
    path = save_encoders(tmp_path / "e.pt", TinyCNN(3), TinyCNN(3),
                         {"arch": "tiny", "vision_channels": 3, "tactile_channels": 3})
    raw = torch.load(path, weights_only=True)
    raw["tactile"]["extra.weight"] = torch.zeros(1)
    del raw["tactile"]["features.0.bias"]
    torch.save(raw, tmp_path / "broken.pt")
    with pytest.raises(EncoderLoadError) as info:
        load_encoders(tmp_path / "broken.pt")
    assert "features.0.bias" in str(info.value) and "extra.weight" in str(info.value)
    assert "tactile" in str(info.value)
    raw = torch.load(path, weights_only=True)
    raw["meta"]["tactile_channels"] = 6  # a shape mismatch
    torch.save(raw, tmp_path / "shape.pt")
    with pytest.raises(EncoderLoadError, match="tactile"):
        load_encoders(tmp_path / "shape.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(EncoderLoadError):
        load_encoders(tmp_path / "junk.pt")
    with pytest.raises(EncoderLoadError, match="no encoders file"):
        load_encoders(tmp_path / "absent.pt")


def test_init_from_encoders_file_loads_both_backbones(tmp_path):
    vision, tactile = TinyCNN(3), TinyCNN(6)
    path = save_encoders(tmp_path / "e.pt", vision, tactile,
                         {"arch": "tiny", "vision_channels": 3, "tactile_channels": 6})
    model = build_mvitac("tiny", str(path), 6, "mvitac")
    assert model.tactile.backbone.training and model.vision_momentum.backbone.training
    for a, b in zip(model.tactile.backbone.parameters(), tactile.parameters()):
        assert torch.equal(a, b)
    for a, b in zip(model.vision_momentum.backbone.parameters(), vision.parameters()):
        assert torch.equal(a, b)
    with pytest.raises(InitError, match="channels"):
        build_mvitac("tiny", str(path), 3, "mvitac")


def test_projections_are_normalised_per_row():
    head = model_mod.ProjectionHead(8, 4)
    x = torch.randn(3, 8)
    torch.testing.assert_close(head(x), F.normalize(head.net(x), dim=1))


def test_a_checkpoint_given_as_encoders_names_the_file_to_pass(tmp_path):
    """checkpoint.pt sits beside encoders.pt in every run folder: the easy mistake."""
    from mvitac.train.checkpoint import save_checkpoint

    model = build_mvitac("tiny", "random", tactile_channels=3, objective="mvitac")
    optimizer = torch.optim.Adam(model.parameters())
    path = save_checkpoint(tmp_path / "checkpoint.pt", config={}, step=1,
                           model_state=model.state_dict(), optimizer_state=optimizer.state_dict())
    with pytest.raises(EncoderLoadError) as info:
        load_encoders(path)
    assert str(info.value) == (f"{path}: a training checkpoint (checkpoint.pt), not encoders: pass "
                               f"the encoders.pt beside it ({tmp_path / 'encoders.pt'})")
