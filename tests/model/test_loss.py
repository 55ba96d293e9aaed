"""InfoNCE and the combined MViTac objective against hand-written references (explicit loops)."""

import math

import pytest
import torch
import torch.nn.functional as F

from mvitac.model.loss import info_nce, mvitac_loss
from mvitac.model.network import Embeddings

pytestmark = pytest.mark.usefixtures("single_thread")


def unit(*shape, seed):
    return F.normalize(torch.randn(*shape, generator=torch.Generator().manual_seed(seed),
                                   dtype=torch.float64), dim=-1)


def reference_info_nce(query, keys, tau, offset=0):
    """−log( exp(q_i·k_{offset+i}/τ) / Σ_j exp(q_i·k_j/τ) ), averaged over i, with python floats."""
    total = 0.0
    for i in range(query.shape[0]):
        sims = [sum(float(a) * float(b) for a, b in zip(query[i], keys[j])) / tau
                for j in range(keys.shape[0])]
        total += -math.log(math.exp(sims[offset + i]) / sum(math.exp(s) for s in sims))
    return total / query.shape[0]


@pytest.mark.parametrize("tau", [0.07, 0.5, 1.0])
def test_info_nce_matches_explicit_loops(tau):
    q, k = unit(6, 8, seed=1), unit(6, 8, seed=2)
    assert info_nce(q, k, tau).item() == pytest.approx(reference_info_nce(q, k, tau), rel=1e-5)


def test_info_nce_with_keys_of_other_ranks_uses_the_offset():
    q, keys = unit(3, 8, seed=3), unit(9, 8, seed=4)  # three "ranks" of three keys, we are rank 1
    assert info_nce(q, keys, 0.2, label_offset=3).item() == pytest.approx(
        reference_info_nce(q, keys, 0.2, offset=3), rel=1e-5)


def test_uniform_similarities_give_log_batch_size():
    q = torch.zeros(5, 4)
    assert info_nce(q, torch.zeros(5, 4), 0.07).item() == pytest.approx(math.log(5), rel=1e-6)


def embeddings(seed=10):
    names = ["vision_intra_q", "vision_inter_q", "tactile_intra_q", "tactile_inter_q",
             "vision_intra_k", "vision_inter_k", "tactile_intra_k", "tactile_inter_k"]
    return Embeddings(**{n: unit(5, 8, seed=seed + i) for i, n in enumerate(names)})


def test_combined_loss_pairs_each_query_with_the_right_keys():
    e, tau, lam = embeddings(), 0.07, 0.5
    vv = reference_info_nce(e.vision_intra_q, e.vision_intra_k, tau)
    tt = reference_info_nce(e.tactile_intra_q, e.tactile_intra_k, tau)
    vt = reference_info_nce(e.vision_inter_q, e.tactile_inter_k, tau)  # vision → momentum tactile
    tv = reference_info_nce(e.tactile_inter_q, e.vision_inter_k, tau)  # tactile → momentum vision
    terms = mvitac_loss(e, "mvitac", tau, lam)
    assert terms["vv"].item() == pytest.approx(vv, rel=1e-5)
    assert terms["tt"].item() == pytest.approx(tt, rel=1e-5)
    assert terms["vt"].item() == pytest.approx(vt, rel=1e-5)
    assert terms["tv"].item() == pytest.approx(tv, rel=1e-5)
    assert terms["loss"].item() == pytest.approx(vv + tt + lam * (vt + tv), rel=1e-5)


def test_inter_and_intra_objectives_keep_only_their_terms():
    e, tau = embeddings(seed=30), 0.2
    inter = mvitac_loss(e, "inter", tau, lambda_inter=3.0)
    assert set(inter) == {"loss", "vt", "tv"}
    assert inter["loss"].item() == pytest.approx(
        reference_info_nce(e.vision_inter_q, e.tactile_inter_k, tau)
        + reference_info_nce(e.tactile_inter_q, e.vision_inter_k, tau), rel=1e-5)
    intra = mvitac_loss(e, "intra", tau)
    assert set(intra) == {"loss", "vv", "tt"}
    assert intra["loss"].item() == pytest.approx(
        reference_info_nce(e.vision_intra_q, e.vision_intra_k, tau)
        + reference_info_nce(e.tactile_intra_q, e.tactile_intra_k, tau), rel=1e-5)


def test_aligned_keys_have_lower_loss_than_shuffled_keys():
    q = unit(8, 16, seed=50)
    k = F.normalize(q + 0.1 * unit(8, 16, seed=51), dim=-1)  # each key near its own query
    shuffled = k[torch.roll(torch.arange(8), 1)]
    assert info_nce(q, k).item() < 0.1 < 1.0 < info_nce(q, shuffled).item()


def test_unknown_objective_is_refused():
    with pytest.raises(ValueError, match="objective"):
        mvitac_loss(embeddings(), "supervised")
