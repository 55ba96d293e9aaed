"""Process-group set-up under ``torchrun`` and the collectives the trainer needs.

Without torchrun (WORLD_SIZE unset or 1) everything degrades to a single process: no process
group, ``gather_keys`` returns the local keys, reductions are identities.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from ..errors import DeviceError, LaunchError


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


_TORCHRUN = ("torchrun sets RANK, WORLD_SIZE, LOCAL_RANK and MASTER_ADDR for each process it "
             "starts; unset them to run a single process")


def resolve_device(preference: str = "auto", local_rank: int = 0) -> torch.device:
    """The device for ``--device``: "auto" (this rank's GPU when CUDA is available, else the CPU),
    "cpu", "cuda" (this rank's GPU: ``local_rank``) or "cuda:N"."""
    preference = str(preference)
    if preference == "auto":
        preference = "cuda" if torch.cuda.is_available() else "cpu"
    if preference == "cpu":
        return torch.device("cpu")
    kind, _, index = preference.partition(":")
    if kind != "cuda" or (index and not index.isdigit()):
        raise DeviceError(f"unknown device {preference!r} (auto, cpu, cuda or cuda:N)")
    if not torch.cuda.is_available():
        raise DeviceError(f"--device {preference} was asked for but CUDA is not available")
    return torch.device("cuda", int(index) if index else local_rank)


DEVICE_HELP = "auto (CUDA when available), cpu, cuda (this rank's GPU) or cuda:N."


def device_spec(value: str) -> str:
    """A ``--device`` value as every command takes it: auto, cpu, cuda or cuda:N (ValueError)."""
    kind, colon, index = str(value).partition(":")
    if value in ("auto", "cpu", "cuda") or (kind == "cuda" and colon and index.isdigit()):
        return value
    raise ValueError(f"{value!r} is none of auto, cpu, cuda, cuda:N")


def rank_and_world(rank: int | None = None, world_size: int | None = None) -> tuple[int, int]:
    """This process's DDP rank and the world size (given, else torch.distributed, else the
    RANK/WORLD_SIZE that torchrun sets)."""
    if rank is not None and world_size is not None:
        return rank, world_size
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return launch_env()[:2]


def launch_env() -> tuple[int, int, int]:
    """(RANK, WORLD_SIZE, LOCAL_RANK) as torchrun sets them (0, 1, 0 when unset), checked: a
    variable left over in a shell (RANK=1 alone made a run train nothing, silently) or junk
    is a ``LaunchError`` saying so."""
    values = {}
    for name, default in (("RANK", 0), ("WORLD_SIZE", 1), ("LOCAL_RANK", 0)):
        text = os.environ.get(name, str(default))
        try:
            values[name] = int(text)
        except ValueError:
            raise LaunchError(f"{name}={text!r} is not a number ({_TORCHRUN})") from None
    rank, world_size, local_rank = values["RANK"], values["WORLD_SIZE"], values["LOCAL_RANK"]
    if world_size < 1 or not 0 <= rank < world_size or local_rank < 0:
        raise LaunchError(f"RANK={rank}, WORLD_SIZE={world_size}, LOCAL_RANK={local_rank} do not "
                          f"describe a process of a run ({_TORCHRUN})")
    return rank, world_size, local_rank


def init_distributed(device_preference: str = "auto") -> DistInfo:
    """Join the torchrun process group (NCCL on CUDA, gloo on CPU) when WORLD_SIZE > 1."""
    rank, world_size, local_rank = launch_env()
    if world_size > 1 and not dist.is_initialized() and "MASTER_ADDR" not in os.environ:
        raise LaunchError(f"WORLD_SIZE={world_size} without MASTER_ADDR ({_TORCHRUN})")
    device = resolve_device(device_preference, local_rank)
    if world_size > 1 and not dist.is_initialized():
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo",
                                rank=rank, world_size=world_size)
    return DistInfo(rank, world_size, local_rank, device)


def resolve_sync_bn(requested: bool | None, info: DistInfo) -> tuple[bool, str | None]:
    """Whether BatchNorm runs as SyncBatchNorm, and a one-line warning when the default cannot
    apply. ``requested`` None (the default) = on whenever more than one rank runs on CUDA: with
    keys gathered across ranks, per-rank statistics let a query spot the keys of its own rank
    (SimCLR's global BN, MoCo's shuffle BN and MoCo v3's SyncBN exist for this). torch's
    SyncBatchNorm needs CUDA (NCCL); on gloo/CPU it stays off, with the warning."""
    if not info.distributed:
        return False, None
    if info.device.type != "cuda":
        if requested:
            raise ValueError("--sync-bn needs CUDA (torch's SyncBatchNorm does not run on the CPU)")
        if requested is None:
            return False, (f"warning: BatchNorm statistics are per rank ({info.world_size} ranks on "
                           "the CPU/gloo, where SyncBatchNorm cannot run): not equivalent to one "
                           "process on the global batch")
        return False, None
    return requested is not False, None


def shutdown() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


@torch.no_grad()
def gather_keys(keys: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Keys of every rank, concatenated in rank order, without gradient; and where this rank's
    keys start (the offset of its positives' labels). Needs equal batch sizes on all ranks."""
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
        return keys.detach(), 0
    chunks = [torch.empty_like(keys) for _ in range(dist.get_world_size())]
    dist.all_gather(chunks, keys.detach().contiguous())
    return torch.cat(chunks), dist.get_rank() * keys.shape[0]


def mean_across_ranks(values: torch.Tensor) -> torch.Tensor:
    """The average of ``values`` over ranks (a detached copy; the input is unchanged)."""
    values = values.detach().clone()
    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        dist.all_reduce(values)
        values /= dist.get_world_size()
    return values
