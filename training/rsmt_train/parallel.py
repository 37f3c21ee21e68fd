"""Where a stage trains (torch): one process or torchrun's processes, the device, each process's
window streams, and the numerics of the forward pass.

`torchrun --nproc_per_node N -m rsmt_train.train ...` starts N processes that train one model with
DistributedDataParallel (gloo on CPU, NCCL on CUDA): each process rolls out its own windows,
gradients are averaged, rank 0 writes checkpoints and logs. A process draws its windows from its
*streams*: before each step a stream seeds its window RNG and torch's generator (the roll-out's
noise, dropout) from (seed, global stream index, step). A step's gradient is the mean over every
stream's sub-batch. So one process with `--streams 2` at batch 2B
takes the same steps, up to rounding, as two processes at batch B: the processes only divide the
streams between them.
"""
from __future__ import annotations

import os
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.distributed as dist

PRECISIONS = ("auto", "fp32", "bf16")


@dataclass(frozen=True)
class Procs:
    """This process's place: rank of world, and its device."""

    rank: int = 0
    world: int = 1
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        """Rank 0: the process that writes checkpoints, logs and plots."""
        return self.rank == 0

    def barrier(self):
        if self.world > 1:
            dist.barrier()

    def any(self, flag: bool) -> bool:
        """True on every process when it is true on one (a stop signal, a deadline)."""
        if self.world == 1:
            return flag
        t = torch.tensor([float(flag)], device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item())

    def mean(self, values: dict) -> dict:
        """Floats averaged over the processes (the same keys on every one)."""
        if self.world == 1 or not values:
            return values
        keys = sorted(values)
        t = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return dict(zip(keys, (t / self.world).tolist()))


def start(device: str = "cpu") -> Procs:
    """This process's Procs: torchrun's process group when its environment has WORLD_SIZE > 1
    (NCCL on CUDA, gloo on CPU; one CUDA device per process, LOCAL_RANK), else one process."""
    world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device == "cuda":
        if not torch.cuda.is_available():
            raise SystemExit("--device cuda: torch sees no CUDA device")
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    elif device == "cpu":
        dev = torch.device("cpu")
    else:
        raise SystemExit(f"--device {device!r}: cpu or cuda")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return Procs(rank, world, dev)


def stop(procs: Procs):
    """Leave the process group (after every process's last collective)."""
    if procs.world > 1 and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


@dataclass
class Stream:
    """Where one sub-batch comes from. `start(step)` seeds the step's draws: `rng` for its
    windows, torch's generator for its forward pass (noise, dropout), both from (seed, index,
    step), so a step draws the same whether the run was resumed or not."""

    index: int  # global: rank * streams per process + k
    seed: int
    rng: np.random.Generator | None = None

    def start(self, step: int):
        self.rng = np.random.default_rng([self.seed, self.index, step])
        torch.manual_seed(int(np.random.SeedSequence([self.seed, self.index, step, 1]).generate_state(1)[0]))


def streams(procs: Procs, per_process: int, seed: int) -> list:
    """This process's streams."""
    return [Stream(procs.rank * per_process + k, seed) for k in range(per_process)]


def resolve_precision(precision: str, device: torch.device, bf16_holds: bool) -> str:
    """`auto`: bf16 where the device computes it natively (CPUs with AVX512-BF16 or AMX, CUDA
    devices that support it) and the stage's loss holds in it (config.StageConfig.bf16), else fp32."""
    if precision != "auto":
        return precision
    if not bf16_holds:
        return "fp32"
    if device.type == "cuda":
        native = torch.cuda.is_bf16_supported()
    else:
        native = any(getattr(torch.cpu, f, lambda: False)() for f in ("_is_avx512_bf16_supported",
                                                                       "_is_amx_tile_supported"))
    return "bf16" if native else "fp32"


def autocast(device: torch.device, precision: str):
    """The forward pass's context: bf16 autocast, or nothing for fp32. Losses that need f32
    (forward kinematics) leave it themselves (losses.LossGeometry)."""
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return nullcontext()


def to_device(x, device: torch.device):
    """Tensors in tuples, lists and dicts moved to `device`; everything else as it is."""
    if isinstance(x, torch.Tensor):
        return x.to(device, non_blocking=True)
    if isinstance(x, dict):
        return {k: to_device(v, device) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return type(x)(to_device(v, device) for v in x)
    return x
