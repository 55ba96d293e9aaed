"""Which view goes to which network: every embedding ``MViTac.forward`` returns is recomputed by
hand from the module it must come from and the view it must see (queries → online towers, keys →
momentum towers, vision → vision, tactile → tactile), for every objective."""

import pytest
import torch
import torch.nn.functional as F

from mvitac.model.backbones import TinyCNN
from mvitac.model.network import MViTac

# field of Embeddings -> (tower attribute, head, view)
ROUTES = {
    "vision_intra_q": ("vision", "intra", "vision_q"),
    "vision_inter_q": ("vision", "inter", "vision_q"),
    "tactile_intra_q": ("tactile", "intra", "tactile_q"),
    "tactile_inter_q": ("tactile", "inter", "tactile_q"),
    "vision_intra_k": ("vision_momentum", "intra", "vision_k"),
    "vision_inter_k": ("vision_momentum", "inter", "vision_k"),
    "tactile_intra_k": ("tactile_momentum", "intra", "tactile_k"),
    "tactile_inter_k": ("tactile_momentum", "inter", "tactile_k"),
}
USED_HEADS = {"mvitac": {"intra", "inter"}, "inter": {"inter"}, "intra": {"intra"}}


def by_hand(model: MViTac, tower: str, head: str, view: torch.Tensor) -> torch.Tensor:
    """backbone → head MLP → L2 normalisation, written out without Tower.forward."""
    module = getattr(model, tower)
    return F.normalize(getattr(module, head).net(module.backbone(view)), dim=-1)


@pytest.mark.parametrize("objective", ["mvitac", "inter", "intra"])
def test_every_tower_sees_its_own_view(objective):
    torch.manual_seed(0)
    model = MViTac(TinyCNN(3), TinyCNN(6), objective=objective, projection_dim=8)
    with torch.no_grad():  # momentum copies that differ from the online ones, as after training
        for tower in (model.vision_momentum, model.tactile_momentum):
            for p in tower.parameters():
                p.add_(0.1 * torch.randn_like(p))
    views = {"vision_q": torch.randn(4, 3, 16, 16), "vision_k": torch.randn(4, 3, 16, 16),
             "tactile_q": torch.randn(4, 6, 16, 16), "tactile_k": torch.randn(4, 6, 16, 16)}
    embeddings = model(views["vision_q"], views["vision_k"], views["tactile_q"], views["tactile_k"])
    checked = 0
    for field, (tower, head, view) in ROUTES.items():
        got = getattr(embeddings, field)
        if head not in USED_HEADS[objective]:
            assert got is None, field
            continue
        with torch.no_grad():
            expected = by_hand(model, tower, head, views[view])
        torch.testing.assert_close(got.detach(), expected, msg=lambda m: f"{field}: {m}")
        # and it is not what any other tower/view pairing would give
        for other_tower, _, other_view in ROUTES.values():
            if (other_tower, other_view) != (tower, view) and \
                    views[other_view].shape[1] == views[view].shape[1] and \
                    other_tower.split("_")[0] == tower.split("_")[0]:
                with torch.no_grad():
                    wrong = by_hand(model, other_tower, head, views[other_view])
                assert not torch.allclose(got.detach(), wrong), (field, other_tower, other_view)
        checked += 1
    assert checked == 4 * len(USED_HEADS[objective])
    # keys carry no gradient, queries do
    assert all(getattr(embeddings, f) is None or not getattr(embeddings, f).requires_grad
               for f in ROUTES if f.endswith("_k"))
    assert all(getattr(embeddings, f) is None or getattr(embeddings, f).requires_grad
               for f in ROUTES if f.endswith("_q"))
