"""Two CPU processes (gloo) compute what one process computes on the concatenated batch."""

import json
import os
import socket
import subprocess
import sys

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.nn.parallel import DistributedDataParallel

from mvitac.model.backbones import TinyCNN
from mvitac.model.momentum import update_momentum
from mvitac.model.network import MViTac
from mvitac.runtime.distributed import DistInfo, resolve_sync_bn
from mvitac.train.config import TrainConfig
from mvitac.train.loop import train_step
from train_helpers import write_shards

pytestmark = pytest.mark.usefixtures("single_thread")

BATCH = 8


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def seeded_model():
    torch.manual_seed(0)
    return MViTac(TinyCNN(3), TinyCNN(3), projection_dim=16)


def full_batch():
    g = torch.Generator().manual_seed(1)
    return [torch.randn(BATCH, 3, 24, 24, generator=g) for _ in range(4)]


def one_step(engine, model, views):
    config = TrainConfig()
    config.objective.temperature = 0.2
    # plain SGD: the step is linear in the gradient, so equal gradients show as equal weights
    optimizer = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=0.5)
    terms = train_step(engine, optimizer, views, config, torch.device("cpu"))
    update_momentum(model.momentum_pairs, 0.9)
    return terms


def rank_main(rank, world, port, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    model = seeded_model()
    share = BATCH // world
    local = [v[rank * share:(rank + 1) * share] for v in full_batch()]
    terms = one_step(DistributedDataParallel(model), model, local)
    if rank == 0:
        torch.save({"terms": terms, "state": model.state_dict()}, out)
    dist.destroy_process_group()


@pytest.mark.slow  # real processes over gloo
def test_two_gloo_ranks_match_one_process_on_the_concatenated_batch(tmp_path):
    out = tmp_path / "rank0.pt"
    mp.spawn(rank_main, args=(2, free_port(), str(out)), nprocs=2, join=True)
    ddp = torch.load(out, weights_only=True)

    model = seeded_model()
    single = one_step(model, model, full_batch())
    assert set(ddp["terms"]) == set(single) == {"loss", "vv", "tt", "vt", "tv"}
    for name, value in single.items():
        assert abs(ddp["terms"][name] - value) < 1e-5 * max(1.0, abs(value)), name
    for key, value in model.state_dict().items():  # same gradients → same Adam step and EMA
        torch.testing.assert_close(ddp["state"][key], value, rtol=1e-5, atol=1e-6)
    assert not torch.equal(model.state_dict()["vision.inter.net.0.weight"],
                           seeded_model().state_dict()["vision.inter.net.0.weight"])


@pytest.mark.slow  # real processes over gloo
@pytest.mark.parametrize("ranks, shards, workers", [(2, 4, 0), (3, 1, 2)])
def test_torchrun_trains_end_to_end(tmp_path, ranks, shards, workers):
    """(3, 1, 2): one shard for 3 ranks × 2 workers, which crashed every rank but one."""
    write_shards(tmp_path / "shards", "tag", samples=16, shards=shards)
    run = tmp_path / "run"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
               "--nproc_per_node", str(ranks), "-m", "mvitac.train", str(tmp_path / "shards"),
               "--out", str(run), "--steps", "3", "--backbone", "tiny", "--init", "random",
               "--image-size", "32", "--batch-size", "4", "--workers", str(workers),
               "--shuffle-buffer", "8", "--log-every", "1", "--no-progress", "--device", "cpu"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("trained 3 steps") == 1  # only rank 0 reports
    # gloo cannot run SyncBatchNorm: the default stays off and says so, once, in one line
    warnings = [line for line in done.stderr.splitlines() if "BatchNorm statistics are per rank" in line]
    assert len(warnings) == 1, done.stderr[-3000:]
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [1, 2, 3]  # written once, by rank 0
    assert records[-1]["samples_seen"] == 3 * 4 * ranks
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 3
    assert (run / "encoders.pt").is_file() and (run / "loss_curve.png").is_file()


CUDA, CPU = torch.device("cuda", 0), torch.device("cpu")


@pytest.mark.parametrize("requested, world, device, expected, warns", [
    (None, 1, CUDA, False, False),  # one rank: nothing to synchronise
    (None, 4, CUDA, True, False),  # the default under DDP on GPUs
    (False, 4, CUDA, False, False),  # --no-sync-bn
    (True, 4, CUDA, True, False),
    (None, 2, CPU, False, True),  # gloo: off, with a warning
    (False, 2, CPU, False, False),  # asked off: no warning
])
def test_sync_bn_is_on_by_default_for_several_cuda_ranks(requested, world, device, expected, warns):
    use, warning = resolve_sync_bn(requested, DistInfo(0, world, 0, device))
    assert use is expected
    assert (warning is not None) is warns
    if warning:
        assert "\n" not in warning and warning.startswith("warning:")


def test_sync_bn_asked_for_on_gloo_is_an_error():
    with pytest.raises(ValueError, match="needs CUDA"):
        resolve_sync_bn(True, DistInfo(0, 2, 0, CPU))
