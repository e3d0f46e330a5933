"""The torch training loop shared by the MLP and the LSTM.

Weighted mean squared error on normalized outputs (each pair's squared error, averaged over ``v`` and
``omega``, times its weight, divided by the batch's total weight), mini-batches in a seeded random
order, optional input noise, AdamW or Adam, gradient clipping, and early stopping on the validation
part with the best weights restored. It runs on the CPU with every core (``torch.set_num_threads``,
restored afterwards): training happens in its own process, never in the loop's.

Reproducible: the seed fixes the initial weights, the batch order and the noise, so the same data and
config give the same weights bit for bit on the same machine.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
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
) -> FitLog:
    """Train ``net`` in place on windows ``x`` ``(n, W, F)``, targets ``y`` ``(n, 2)``, weights ``w``.

    ``threads`` (default: every core) is torch's thread count for the fit. Pass fewer when the
    machine is shared, e.g. with a live 50 Hz loop: torch's worker threads spin while they wait, and
    on an oversubscribed CPU that slows the fit many times over and starves the other processes.
    """
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(threads or os.cpu_count() or 1)
    try:
        return _fit(net, x, y, w, val, optim=optim, seed=seed, progress=progress, cancel=cancel)
    finally:
        torch.set_num_threads(previous_threads)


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
) -> FitLog:
    generator = torch.Generator().manual_seed(seed)
    order_rng = np.random.default_rng(seed)
    xt = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
    yt = torch.from_numpy(np.ascontiguousarray(y, dtype=np.float32))
    wt = torch.from_numpy(np.asarray(w, dtype=np.float32))
    val_t = None
    if val is not None and len(val[0]):
        val_t = tuple(torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)) for a in val)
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
    for epoch in range(1, optim.max_epochs + 1):
        net.train()
        total = 0.0
        weight_sum = 0.0
        perm = torch.from_numpy(order_rng.permutation(n))
        for lo in range(0, n, optim.batch_size):
            if cancel is not None and cancel.is_set():
                raise TrainingCancelledError("training cancelled")
            idx = perm[lo : lo + optim.batch_size]
            xb, yb, wb = xt[idx], yt[idx], wt[idx]
            if optim.input_noise_std > 0:
                xb = xb + optim.input_noise_std * torch.randn(xb.shape, generator=generator)
            opt.zero_grad(set_to_none=True)
            loss = _weighted_mse(net(xb), yb, wb)
            loss.backward()  # type: ignore[no-untyped-call]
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
            with torch.no_grad():
                val_loss = float(_weighted_mse(net(val_t[0]), val_t[1], val_t[2]))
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


__all__ = ["FitLog", "fit_torch", "seed_everything"]
