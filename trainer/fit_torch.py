"""The torch training loop shared by the MLP and the LSTM.

Weighted mean squared error on normalized outputs (each pair's squared error, averaged over ``v`` and
``omega``, times its weight, divided by the batch's total weight), mini-batches in a seeded random
order (each epoch all the windows, or a random ``epoch_windows`` of them), optional input noise, AdamW
or Adam, gradient clipping, and early stopping on the validation part (or an evenly spaced
``val_windows`` of it) with the best weights restored. It runs on the CPU on one torch thread per
shard of a batch (see :func:`fit_torch`): training happens in its own process, never in the loop's.

Reproducible: the seed fixes the initial weights, the batch order, the epochs' subsets and the noise,
so the same data and config give the same weights bit for bit on the same machine, on any number of
threads.

On a GPU (``device="cuda"``, :func:`resolve_device`) the same loop runs with the net, the windows,
every batch and the noise on the device: the initial weights are drawn on the CPU as always (so they
are the CPU run's), the noise comes from a generator on the device seeded with the same seed, and the
net is moved back to the CPU when the fit ends, so the checkpoint is written from CPU tensors in the
same format. The weights are not the CPU run's bit for bit (the GPU's kernels round differently, and
early stopping can amplify that), as with any other machine.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from trainer.config import OptimConfig
from trainer.errors import TrainingCancelledError
from trainer.progress import Progress

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


@dataclass
class FitLog:
    epochs_run: int = 0
    train_losses: list[float] = field(default_factory=list)
    """Per epoch, the weighted training loss (normalized units, with noise, as optimised)."""
    val_losses: list[float] = field(default_factory=list)
    """Per epoch, the weighted validation loss (normalized units); empty without a validation part."""
    best_epoch: int = 0
    """1-based epoch whose weights were kept."""
    stopped_early: bool = False
    diverged: bool = False
    """The loss became NaN or inf; training stopped and the last finite weights were kept."""


class DeviceUnavailableError(ValueError):
    """``--device cuda`` where torch sees no CUDA device."""


def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda`` or ``auto`` (cuda when torch sees a GPU, else cpu) as a torch device.

    Raises :class:`DeviceUnavailableError` for ``cuda`` without a CUDA device, ``ValueError`` for a
    name that is none of the three.
    """
    if name == "cpu":
        return torch.device("cpu")
    if name not in ("cuda", "auto"):
        raise ValueError(f"device must be cpu, cuda or auto, got {name!r}")
    if torch.cuda.is_available():
        return torch.device("cuda")
    if name == "auto":
        return torch.device("cpu")
    build = f"torch {torch.__version__}" + (", a CPU-only build" if torch.version.cuda is None else "")
    raise DeviceUnavailableError(
        f"--device cuda: no CUDA device here (torch.cuda.is_available() is False; {build}); "
        "use --device cpu or auto"
    )


def seed_everything(seed: int) -> None:
    """Seed torch's global generator (initial weights); batch order and noise have their own."""
    torch.manual_seed(seed)


def fit_torch(
    net: nn.Module,
    x: F32,
    y: F32,
    w: F64,
    val: tuple[F32, F32, F64] | None,
    *,
    optim: OptimConfig,
    seed: int,
    progress: Callable[[Progress], None] | None = None,
    cancel: threading.Event | None = None,
    threads: int | None = None,
    device: torch.device | str = "cpu",
) -> FitLog:
    """Train ``net`` in place on windows ``x`` ``(n, W, F)``, targets ``y`` ``(n, 2)``, weights ``w``.

    The fit runs on one torch thread (set for the fit, restored after), whatever ``threads`` says.
    These nets are too small for torch's threads: they meet at a barrier after every small product (100
    times per batch in the LSTM) and spin while they wait, so with another process busy on a 2-core
    machine two of them ran the LSTM's fit 20 to 50 times slower than one, and the MLP's 10 times
    (``docs/training.md``, "Training speed"); on an idle machine two gained the LSTM about 15 %. One
    thread or two give the same weights bit for bit.

    ``threads`` (default: every core) only bounds how many of the ``optim.batch_shards`` shards of a
    batch run at once, each on its own thread (see :class:`~trainer.config.OptimConfig`); the shards'
    gradients are summed in shard order, so the weights never depend on ``threads`` either.

    ``device``: where the net, the batches and the noise live during the fit (``cpu``, or ``cuda`` from
    :func:`resolve_device`); ``net`` is on the CPU again when this returns.
    """
    workers = max(1, threads or os.cpu_count() or 1)
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    lanes = min(workers, optim.batch_shards)
    pool = None
    if lanes > 1:
        pool = ThreadPoolExecutor(lanes - 1, "fit-shard", initializer=torch.set_num_threads, initargs=(1,))
    try:
        return _fit(
            net,
            x,
            y,
            w,
            val,
            optim=optim,
            seed=seed,
            progress=progress,
            cancel=cancel,
            pool=pool,
            lanes=lanes,
            device=torch.device(device),
        )
    finally:
        if pool is not None:
            pool.shutdown()
        torch.set_num_threads(previous_threads)
        net.to("cpu")


def epoch_size(n: int, optim: OptimConfig) -> int:
    """Windows one epoch trains on: ``optim.epoch_windows``, or all ``n`` when fewer (or no budget)."""
    return n if optim.epoch_windows is None else min(n, optim.epoch_windows)


def validation_subset(n: int, limit: int | None) -> npt.NDArray[np.int64]:
    """Indices of the validation windows scored each epoch: all ``n``, or ``limit`` evenly spaced.

    The validation part is one stretch of time in order, so evenly spaced windows are a fixed stride
    through it (no randomness: every epoch is scored on the same windows).
    """
    if limit is None or n <= limit:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, limit).round().astype(np.int64))


_VAL_CHUNK = 1024
"""Validation windows per forward pass (bounded memory; the score does not depend on it beyond rounding)."""


def _validation_loss(net: nn.Module, val: tuple[torch.Tensor, ...]) -> float:
    x, y, w = val
    with torch.no_grad():
        pred = torch.cat([net(x[lo : lo + _VAL_CHUNK]) for lo in range(0, len(x), _VAL_CHUNK)])
        return float(_weighted_mse(pred, y, w))


Batch = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""Windows, targets and weights of (part of) a batch."""
ShardResult = tuple[tuple[torch.Tensor, ...], torch.Tensor]
"""A shard's gradient (one tensor per parameter) and its part of the loss."""


def _shard_loss(net: nn.Module, params: list[nn.Parameter], shard: Batch, total: torch.Tensor) -> ShardResult:
    """One shard's part of the batch loss (its weighted squared errors over the whole batch's weight)
    and that part's gradient, returned rather than accumulated into ``.grad``."""
    x, y, w = shard
    part = ((((net(x) - y) ** 2).mean(dim=1)) * w).sum() / total
    return torch.autograd.grad(part, params), part.detach()


def _sharded_backward(
    net: nn.Module,
    params: list[nn.Parameter],
    batch: Batch,
    *,
    shards: int,
    pool: ThreadPoolExecutor | None,
    lanes: int,
) -> torch.Tensor:
    """The batch's loss, with its gradient in ``.grad``, computed as ``shards`` shards (on this thread
    and the ``pool``'s) whose gradients are summed in shard order, so the result never depends on the
    threads."""
    total = batch[2].sum()
    split = zip(*(t.tensor_split(shards) for t in batch), strict=True)
    parts: list[Batch] = [part for part in split if len(part[0])]
    futures: dict[int, Future[ShardResult]] = {}
    if pool is not None:  # shard k runs on lane k % lanes; lane 0 is this thread
        futures = {
            k: pool.submit(_shard_loss, net, params, part, total) for k, part in enumerate(parts) if k % lanes
        }
    mine = {k: _shard_loss(net, params, part, total) for k, part in enumerate(parts) if k not in futures}
    results = [mine[k] if k in mine else futures[k].result() for k in range(len(parts))]
    for i, p in enumerate(params):
        grad = results[0][0][i]
        for r in results[1:]:
            grad = grad + r[0][i]
        p.grad = grad
    loss = results[0][1]
    for r in results[1:]:
        loss = loss + r[1]
    return loss


def _weighted_mse(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    per_pair = ((pred - target) ** 2).mean(dim=1)
    return (per_pair * weight).sum() / weight.sum()


def _fit(
    net: nn.Module,
    x: F32,
    y: F32,
    w: F64,
    val: tuple[F32, F32, F64] | None,
    *,
    optim: OptimConfig,
    seed: int,
    progress: Callable[[Progress], None] | None,
    cancel: threading.Event | None,
    pool: ThreadPoolExecutor | None = None,
    lanes: int = 1,
    device: torch.device | None = None,
) -> FitLog:
    device = device or torch.device("cpu")
    net.to(device)
    generator = torch.Generator(device=device).manual_seed(seed)
    order_rng = np.random.default_rng(seed)
    xt = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(device)
    yt = torch.from_numpy(np.ascontiguousarray(y, dtype=np.float32)).to(device)
    wt = torch.from_numpy(np.asarray(w, dtype=np.float32)).to(device)
    val_t = None
    if val is not None and len(val[0]):
        keep = validation_subset(len(val[0]), optim.val_windows)
        val_t = tuple(
            torch.from_numpy(np.ascontiguousarray(a[keep], dtype=np.float32)).to(device) for a in val
        )
    params = list(net.parameters())
    opt: torch.optim.Optimizer
    if optim.optimizer == "adamw":
        opt = torch.optim.AdamW(params, lr=optim.lr, weight_decay=optim.weight_decay)
    else:
        opt = torch.optim.Adam(params, lr=optim.lr, weight_decay=optim.weight_decay)
    log = FitLog()
    best_loss = math.inf
    best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    stale = 0
    started = time.perf_counter()
    n = len(xt)
    per_epoch = epoch_size(n, optim)
    for epoch in range(1, optim.max_epochs + 1):
        net.train()
        total = 0.0
        weight_sum = 0.0
        # a fresh random subset every epoch (all of them, in a new order, when the budget covers n)
        perm = torch.from_numpy(order_rng.permutation(n)[:per_epoch]).to(device)
        for lo in range(0, per_epoch, optim.batch_size):
            if cancel is not None and cancel.is_set():
                raise TrainingCancelledError("training cancelled")
            idx = perm[lo : lo + optim.batch_size]
            xb, yb, wb = xt[idx], yt[idx], wt[idx]
            if optim.input_noise_std > 0:
                noise = torch.randn(xb.shape, generator=generator, device=device)
                xb = xb + optim.input_noise_std * noise
            opt.zero_grad(set_to_none=True)
            if optim.batch_shards == 1:
                loss = _weighted_mse(net(xb), yb, wb)
                loss.backward()  # type: ignore[no-untyped-call]
            else:
                loss = _sharded_backward(
                    net, params, (xb, yb, wb), shards=optim.batch_shards, pool=pool, lanes=lanes
                )
            if optim.grad_clip is not None:
                nn.utils.clip_grad_norm_(params, optim.grad_clip)
            opt.step()
            total += float(loss.detach()) * float(wb.sum())
            weight_sum += float(wb.sum())
        train_loss = total / weight_sum if weight_sum > 0 else math.nan
        log.train_losses.append(train_loss)
        log.epochs_run = epoch
        val_loss: float | None = None
        if val_t is not None:
            net.eval()
            val_loss = _validation_loss(net, val_t)
            log.val_losses.append(val_loss)
        watched = val_loss if val_loss is not None else train_loss
        if not math.isfinite(train_loss) or not math.isfinite(watched):
            log.diverged = True
            break
        if val_t is None:  # no validation: keep the last epoch (and only a finite one)
            best_loss, log.best_epoch = watched, epoch
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        elif watched < best_loss:
            best_loss, log.best_epoch, stale = watched, epoch, 0
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            stale += 1
        if progress is not None:
            elapsed = time.perf_counter() - started
            progress(
                Progress(
                    epoch=epoch,
                    max_epochs=optim.max_epochs,
                    loss=train_loss,
                    val_loss=val_loss,
                    elapsed_s=elapsed,
                    eta_s=elapsed / epoch * (optim.max_epochs - epoch),
                )
            )
        if val_t is not None and optim.patience is not None and stale >= optim.patience:
            log.stopped_early = True
            break
    net.load_state_dict(best_state)  # the best validation epoch, or the last finite one
    return log


__all__ = [
    "DeviceUnavailableError",
    "FitLog",
    "epoch_size",
    "fit_torch",
    "resolve_device",
    "seed_everything",
    "validation_subset",
]
