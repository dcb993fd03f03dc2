"""Data-parallel training under ``torchrun`` for torch learners: the process group (gloo on
CPU, NCCL on CUDA, one process per GPU) and a check that the ranks stayed in sync. rsl_rl's PPO
averages the gradients itself (its ``multi_gpu`` config); see docs/architecture.md "Scale-out"."""

from __future__ import annotations

import torch

from dexrl.runtime import distributed_info


def setup(device: str) -> tuple[dict | None, str]:
    """torch.distributed under torchrun (gloo on CPU, NCCL on CUDA); rsl_rl's multi-GPU cfg."""
    rank, local, world = distributed_info()
    if world == 1:
        return None, device
    import torch.distributed as dist

    if device.startswith("cuda"):
        device = f"cuda:{local}"
        torch.cuda.set_device(local)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return {"global_rank": rank, "local_rank": local, "world_size": world}, device


def check_in_sync(model: torch.nn.Module, lead: bool, world: int) -> None:
    """Data-parallel ranks must hold the same weights of ``model`` (the actor or student) after
    training (gradients averaged)."""
    import torch.distributed as dist

    total = sum(p.detach().double().sum() for p in model.parameters())
    lo, hi = total.clone(), total.clone()
    dist.all_reduce(lo, op=dist.ReduceOp.MIN)
    dist.all_reduce(hi, op=dist.ReduceOp.MAX)
    if float(hi - lo) > 1e-6 * max(1.0, abs(float(total))):
        raise RuntimeError(f"ranks diverged: actor weight sums span [{float(lo)}, {float(hi)}]")
    if lead:
        print(f"dexrl: actor weights identical on all {world} processes", flush=True)


def teardown() -> None:
    """Leave the process group (waiting for every rank first). Without it, gloo's threads can
    outlive the interpreter and abort a rank at exit ("terminate called without an active
    exception")."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()
