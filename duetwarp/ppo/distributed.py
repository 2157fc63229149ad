"""torch.distributed helpers for data-parallel PPO (one process per GPU, launched by torchrun)."""

from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass
from typing import Iterable

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    """Rank layout of this process: global rank, world size, local rank and its torch device."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device


def init_distributed(backend: str | None = None, device: str | None = None) -> DistInfo:
    """Initialize the default process group from torchrun env vars (RANK, WORLD_SIZE, LOCAL_RANK).

    Without WORLD_SIZE > 1 nothing is initialized and a single-process DistInfo is returned.
    The backend defaults to nccl when CUDA is available (and `device` is not "cpu"), else gloo.
    On CUDA the current device is set to cuda:LOCAL_RANK.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = torch.cuda.is_available() and device != "cpu"
    if use_cuda:
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
    else:
        dev = torch.device("cpu")
    if world > 1 and not dist.is_initialized():
        backend = backend or ("nccl" if use_cuda else "gloo")
        kwargs = {"device_id": dev} if backend == "nccl" else {}
        dist.init_process_group(backend=backend, init_method="env://", rank=rank,
                                world_size=world, **kwargs)
    return DistInfo(rank=rank, world_size=world, local_rank=local_rank, device=dev)


def free_port() -> int:
    """A free TCP port on 127.0.0.1 for a single-host rendezvous (MASTER_PORT)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def is_distributed() -> bool:
    """True when a process group with more than one rank is initialized."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def world_size() -> int:
    """Number of ranks (1 without a process group)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def rank() -> int:
    """Global rank of this process (0 without a process group)."""
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def is_main() -> bool:
    """True on rank 0 (and in single-process runs): the rank that logs and saves checkpoints."""
    return rank() == 0


def barrier() -> None:
    """Synchronize all ranks (no-op without a process group)."""
    if is_distributed():
        dist.barrier()


_SHUTDOWN_COUNTER = "duetwarp/ranks_shut_down"
"""Store key the ranks other than 0 increment once their process group is destroyed (see shutdown)."""


def shutdown(*, timeout_s: float = 60.0) -> None:
    """Leave the process group in a fixed order: all ranks pass a barrier, the others tear down, rank 0 last.

    No-op without a process group. Without the barrier a rank that tears down its gloo connections while a
    peer is still finishing its last collective can abort the peer's process (std::terminate in the transport
    thread). Rank 0 also hosts the rendezvous store under a tcp:// or env:// init without torchrun's agent,
    so it waits (up to timeout_s [s]) until every other rank has destroyed its group and said so through the
    store before it destroys its own and takes the store down with it: no rank is mid-teardown when rank 0's
    sockets close.
    """
    if not (dist.is_available() and dist.is_initialized()):
        return
    world = dist.get_world_size()
    if world == 1:
        dist.destroy_process_group()
        return
    dist.barrier()
    store = dist.distributed_c10d._get_default_store()  # outlives the group: the Python object keeps it
    if dist.get_rank() != 0:
        dist.destroy_process_group()
        try:
            store.add(_SHUTDOWN_COUNTER, 1)
        except Exception:  # noqa: BLE001  rank 0 already gone (it timed out): nothing is left to coordinate
            pass
        return
    deadline = time.monotonic() + timeout_s
    while store.add(_SHUTDOWN_COUNTER, 0) < world - 1 and time.monotonic() < deadline:
        time.sleep(0.005)
    dist.destroy_process_group()


def all_reduce_mean_(t: torch.Tensor) -> torch.Tensor:
    """Average tensor t over ranks in place (no-op single-process); returns t."""
    if is_distributed():
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
        t.div_(dist.get_world_size())
    return t


def _flat_apply(tensors: list[torch.Tensor], fn) -> None:
    """Flatten tensors into one buffer, apply the collective fn(buffer) and copy the result back."""
    if not tensors:
        return
    flat = torch.cat([t.reshape(-1) for t in tensors])
    fn(flat)
    offset = 0
    for t in tensors:
        n = t.numel()
        t.copy_(flat[offset:offset + n].view_as(t))
        offset += n


def all_reduce_grads(module_or_params: nn.Module | Iterable[nn.Parameter]) -> None:
    """Average the gradients of all trainable parameters over ranks with one flat all-reduce.

    Parameters without a gradient get a zero gradient first, so every rank reduces the same layout.
    """
    if not is_distributed():
        return
    params = (list(module_or_params.parameters()) if isinstance(module_or_params, nn.Module)
              else list(module_or_params))
    grads = []
    for p in params:
        if not p.requires_grad:
            continue
        if p.grad is None:
            p.grad = torch.zeros_like(p)
        grads.append(p.grad)
    ws = dist.get_world_size()

    def _reduce(flat: torch.Tensor) -> None:
        """Sum then divide by the world size."""
        dist.all_reduce(flat, op=dist.ReduceOp.SUM)
        flat.div_(ws)

    _flat_apply(grads, _reduce)


@torch.no_grad()
def broadcast_module(module: nn.Module, src: int = 0) -> None:
    """Copy all parameters and floating/integer buffers of module from rank src to every rank."""
    if not is_distributed():
        return
    by_dtype: dict[torch.dtype, list[torch.Tensor]] = {}
    for t in list(module.parameters()) + list(module.buffers()):
        by_dtype.setdefault(t.dtype, []).append(t.data)
    for tensors in by_dtype.values():
        _flat_apply(tensors, lambda flat: dist.broadcast(flat, src=src))
