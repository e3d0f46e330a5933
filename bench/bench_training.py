"""Training time on 2 cores: each model on 110 s (5,500 ticks) and 10 min (30,000 ticks) of demonstrations.

Run: ``python bench/bench_training.py [--long-seconds 600]``

Records simulated demonstrations (the synthetic demonstrator on ``random``), then trains MLP, LSTM and
SVM (inputs RA, the default preset, early stopping as configured) on each and reports wall time, epochs
run and test MSE. The peer, measured in the same run on the same LSTM windows, is the plain approach:
50 epochs of ``nn.LSTM(4, 32)`` + linear head at batch 64 with Adam and no early stopping (MEASURED.md:
about 22 s on 5,500 windows and 130 s on 30,000). Targets: LSTM ≤ 20 s and ≤ 90 s; SVM ≤ 10 s on 110 s.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from app.simulate import SimulateConfig, run_simulation
from trainer.config import TrainConfig
from trainer.dataset import build_dataset
from trainer.policies import ModelName
from trainer.train import train


def demonstration(folder: Path, seconds: float, seed: int) -> Path:
    path = folder / f"demo-{seconds:.0f}s.mcap"
    run_simulation(
        SimulateConfig(out=path, scenario="random", controller="expert", duration_s=seconds, seed=seed)
    )
    return path


def plain_lstm_seconds(session: Path, epochs: int = 50) -> tuple[float, int]:
    """The peer: a textbook torch loop over the same windows (no early stopping, no augmentation)."""
    import torch

    dataset = build_dataset([session], TrainConfig(model="lstm").dataset_config())
    x = torch.from_numpy(np.nan_to_num(dataset.windows(np.arange(len(dataset)))))
    y = torch.from_numpy(dataset.target)
    torch.manual_seed(0)
    lstm, head = torch.nn.LSTM(x.shape[-1], 32, batch_first=True), torch.nn.Linear(32, 2)
    params = [*lstm.parameters(), *head.parameters()]
    optim = torch.optim.Adam(params, lr=3e-3)
    start = time.perf_counter()
    for _ in range(epochs):
        for idx in torch.split(torch.randperm(len(x)), 64):
            out, _ = lstm(x[idx])
            loss = torch.nn.functional.mse_loss(head(out[:, -1]), y[idx])
            optim.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            optim.step()
    return time.perf_counter() - start, len(x)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--short-seconds", type=float, default=110.0)
    parser.add_argument("--long-seconds", type=float, default=600.0)
    parser.add_argument("--skip-peer", action="store_true", help="do not run the plain 50-epoch LSTM peer")
    parser.add_argument(
        "--peer-long", action="store_true", help="also run the peer on the long data (about 2-3 min more)"
    )
    args = parser.parse_args(argv)
    models: tuple[ModelName, ...] = ("mlp", "lstm", "svm")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print("## Training time, inputs RA, default preset (2 cores)\n")
        print("| data | model | pairs (train/test) | epochs | seconds | test MSE | mean predictor |")
        print("|---|---|---|---|---|---|---|")
        sessions = {
            seconds: demonstration(folder, seconds, seed=0)
            for seconds in (args.short_seconds, args.long_seconds)
        }
        for seconds, session in sessions.items():
            for model in models:
                result = train([session], TrainConfig(model=model, inputs="RA"))
                pairs = f"{result.n_train}/{result.n_test}"
                print(
                    f"| {seconds:.0f} s | {model.upper()} | {pairs} | {result.epochs_run} "
                    f"| {result.seconds:.1f} | {result.test_mse:.4f} "
                    f"| {result.mean_predictor_test_mse:.4f} |",
                    flush=True,
                )
        if not args.skip_peer:
            print("\n| data | peer: plain torch LSTM, 50 epochs, batch 64 | windows | seconds |")
            print("|---|---|---|---|")
            for seconds, session in sessions.items():
                if seconds != args.short_seconds and not args.peer_long:
                    continue
                elapsed, windows = plain_lstm_seconds(session)
                print(
                    f"| {seconds:.0f} s | nn.LSTM(4, 32) + Linear | {windows} | {elapsed:.1f} |", flush=True
                )


if __name__ == "__main__":
    main()
