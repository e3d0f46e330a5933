"""Training speed of LSTM-RA (the ``default`` preset) on 10 and 30 minutes of demonstrations, 2 cores.

Run: ``PYTHONPATH=. python bench/bench_train_speed.py [--quick] [--minutes 10,30] [--with-full]``

Records DART-perturbed demonstrations (the synthetic demonstrator on ``random``, seed 0, as
``app/experiments/table1.py::make_demonstration`` does), then per length trains LSTM-RA with
followme's trainer (``trainer.train.train``, the ``default`` preset: data loading, windows, mirroring,
normalization, the fit with early stopping and the train / test figures, all in the wall time) and,
in the same run on the same windows (every pair's 100-tick window, no mirroring), the peer: a plain
torch loop, ``nn.LSTM(4, 32)`` + ``Linear(32, 2)``, Adam at lr 1e-3, MSE, 50 epochs of batch 64 in a
shuffled order, on ``--peer-threads`` torch threads (default 1: with torch's default of every core,
an LSTM loop runs 2-50x slower whenever another process is busy on this 2-core machine, which would
flatter followme; 1 thread is the peer at its best under load). The 30-minute peer (and with
``--quick`` every peer) is timed for ``--peer-epochs`` epochs and extrapolated to 50: the table says so.

This VM's speed changes 2-3x within minutes (other engineers' jobs), so a peer timed minutes before
or after followme can be in another phase. So the peer is also timed for ``--peer-epochs`` epochs
just before and just after followme's training, and ``bracket ratio`` compares followme with the mean
of those two (extrapolated to 50 epochs): the fairest same-conditions figure the table has.

``--with-full`` also trains followme with ``epoch_windows=None, val_windows=None, batch_shards=1``
(every window in every epoch, every validation window scored, the batch in one piece: the trainer's
epochs before issue 15, on one torch thread), as a second peer; ``--with-shards`` also trains it
with ``batch_shards=2`` (two halves of each batch at once on the two cores).

Target (issue 15): 10 minutes in ≤ 90 s, or ≤ 0.7× the peer's time in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from app.sim.disturbance import DisturbanceConfig
from app.simulate import SimulateConfig, run_simulation
from trainer.config import DEFAULT_OPTIM, TrainConfig
from trainer.dataset import build_dataset
from trainer.train import TrainResult, train

PEER_EPOCHS = 50
TARGET_S = 90.0
TARGET_RATIO = 0.7


def demonstration(folder: Path, minutes: float, seed: int = 0) -> Path:
    path = folder / f"demo-random-{minutes:g}min-seed{seed}-perturbed.mcap"
    run_simulation(
        SimulateConfig(
            out=path,
            scenario="random",
            controller="expert",
            duration_s=60.0 * minutes,
            seed=seed,
            disturbance=DisturbanceConfig(),
        )
    )
    return path


def peer_seconds(session: Path, epochs: int, threads: int | None) -> tuple[float, int]:
    """The plain torch loop over the session's windows for ``epochs`` epochs: (seconds, windows)."""
    import torch

    if threads:
        torch.set_num_threads(threads)

    dataset = build_dataset([session], TrainConfig(model="lstm", inputs="RA").dataset_config())
    x = torch.from_numpy(np.nan_to_num(dataset.windows(np.arange(len(dataset)))))
    y = torch.from_numpy(dataset.target)
    torch.manual_seed(0)
    lstm, head = torch.nn.LSTM(x.shape[-1], 32, batch_first=True), torch.nn.Linear(32, 2)
    params = [*lstm.parameters(), *head.parameters()]
    optim = torch.optim.Adam(params, lr=1e-3)
    loss_fn = torch.nn.MSELoss()
    start = time.perf_counter()
    for _ in range(epochs):
        for idx in torch.split(torch.randperm(len(x)), 64):
            out, _ = lstm(x[idx])
            loss = loss_fn(head(out[:, -1]), y[idx])
            optim.zero_grad()
            loss.backward()
            optim.step()
    return time.perf_counter() - start, len(x)


def followme(session: Path, full: bool = False, shards: int = 1) -> tuple[float, TrainResult]:
    optim = dataclasses.replace(DEFAULT_OPTIM, batch_shards=shards) if shards != 1 else None
    if full:
        optim = dataclasses.replace(DEFAULT_OPTIM, epoch_windows=None, val_windows=None, batch_shards=1)
    start = time.perf_counter()
    result = train([session], TrainConfig(model="lstm", inputs="RA", optim=optim))
    return time.perf_counter() - start, result


def warm_up() -> None:
    """Pay the one-off imports (torch, and torch._dynamo on the first optimizer) before any timing."""
    import torch

    torch.optim.Adam(torch.nn.Linear(1, 1).parameters())


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", default="10,30", help="demonstration lengths, comma-separated")
    parser.add_argument(
        "--quick", action="store_true", help="time every peer for --peer-epochs and extrapolate"
    )
    parser.add_argument("--peer-epochs", type=int, default=3, help="epochs timed when extrapolating")
    parser.add_argument(
        "--full-peer-up-to",
        type=float,
        default=10.0,
        help="time the peer's whole 50 epochs up to this many minutes of data (default 10)",
    )
    parser.add_argument(
        "--with-full", action="store_true", help="also train followme without the epoch budget"
    )
    parser.add_argument("--with-shards", action="store_true", help="also train followme with batch_shards=2")
    parser.add_argument(
        "--peer-threads", type=int, default=1, help="the peer's torch threads (0: torch's default)"
    )
    args = parser.parse_args(argv)
    minutes = [float(m) for m in args.minutes.split(",")]
    warm_up()
    load_before = _loadavg()
    rows: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        for m in minutes:
            session = demonstration(Path(tmp), m)
            before, _ = peer_seconds(session, args.peer_epochs, args.peer_threads or None)
            seconds, result = followme(session)
            after, _ = peer_seconds(session, args.peer_epochs, args.peer_threads or None)
            bracket = (before + after) / 2 * PEER_EPOCHS / args.peer_epochs
            full_note = ""
            if args.with_full:
                full_s, full = followme(session, full=True)
                full_note = f"{full_s:.1f} ({full.epochs_run}), test MSE {full.test_mse:.4f}"
            shards_note = ""
            if args.with_shards:
                shards_s, sharded = followme(session, shards=2)
                shards_note = f"{shards_s:.1f} ({sharded.epochs_run}), test MSE {sharded.test_mse:.4f}"
            extrapolate = args.quick or m > args.full_peer_up_to
            epochs = args.peer_epochs if extrapolate else PEER_EPOCHS
            peer_s, windows = peer_seconds(session, epochs, args.peer_threads or None)
            peer_total = peer_s * PEER_EPOCHS / epochs
            peer_note = (
                f"{peer_total:.1f} ({epochs} epochs timed: {peer_s:.1f} s, ×{PEER_EPOCHS / epochs:g})"
                if extrapolate
                else f"{peer_total:.1f}"
            )
            ratio = seconds / peer_total
            bracket_ratio = seconds / bracket
            fast = seconds <= TARGET_S
            near = min(ratio, bracket_ratio) <= TARGET_RATIO
            how = " and ".join(s for s, ok in (("≤ 90 s", fast), ("≤ 0.7×", near)) if ok)
            row = (
                f"| {m:g} | {windows} | {result.n_fit} | {seconds:.1f} ({result.epochs_run}) "
                f"| {result.test_mse:.4f} | {peer_note} | {ratio:.2f} | {bracket:.1f} | {bracket_ratio:.2f} "
                f"| {'yes: ' + how if how else 'no'} |"
            )
            if args.with_full:
                row += f" {full_note} |"
            if args.with_shards:
                row += f" {shards_note} |"
            rows.append(row)
            print(row, flush=True)
    print(
        f"\n## LSTM-RA training time, `default` preset, {os.cpu_count()} cores "
        "(followme seconds include data loading and the figures, not the one-off torch import)\n"
    )
    print(f"load average before / after: {load_before} / {_loadavg()}\n")
    header = (
        "| data minutes | windows | fitted windows (mirrored) | followme s (epochs run) | test MSE "
        f"| peer s: plain torch loop, 50 epochs, batch 64, {args.peer_threads or 'default'} thread(s) "
        "| ratio | peer bracketing followme, s (extrapolated) | bracket ratio | target met |"
    )
    if args.with_full:
        header += " followme, every window every epoch: s (epochs), test MSE |"
    if args.with_shards:
        header += " followme, batch_shards=2: s (epochs), test MSE |"
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for row in rows:
        print(row)


if __name__ == "__main__":
    main()
