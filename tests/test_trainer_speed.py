"""Training speed settings: the per-epoch window budget and the validation subset are honoured,
reproducible, change nothing when the data is small; batch shards give the batch's gradient and the
same weights on any number of threads; old checkpoints' configs read as before."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

from trainer.config import DEFAULT_OPTIM, PAPER_OPTIM, OptimConfig, TrainConfig
from trainer.fit_torch import epoch_size, fit_torch, seed_everything, validation_subset
from trainer.policies.lstm.configuration_lstm import LSTMConfig
from trainer.policies.lstm.modeling_lstm import LSTMNet

N, W, F = 300, 5, 2


class Recorder(nn.Module):
    """A linear model that remembers which windows each training forward pass saw (feature 0, tick 0
    of window ``i`` holds ``i``; the noise is off so the index reads back exactly)."""

    def __init__(self) -> None:
        super().__init__()
        self.head = nn.Linear(W * F, 2)
        self.seen: list[list[int]] = []

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            self.seen.append([int(v) for v in x[:, 0, 0]])
        out: torch.Tensor = self.head(x.reshape(len(x), -1) * 1e-3)
        return out


def data() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(N, W, F)).astype(np.float32)
    x[:, 0, 0] = np.arange(N)
    return x, rng.normal(size=(N, 2)).astype(np.float32), np.ones(N)


def fit(optim: OptimConfig, seed: int = 0, val: bool = False) -> tuple[Recorder, list[set[int]]]:
    x, y, w = data()
    seed_everything(seed)
    net = Recorder()
    v = (x[:100], y[:100], w[:100]) if val else None
    fit_torch(net, x, y, w, v, optim=optim, seed=seed, threads=1)
    per_batch = net.seen
    epochs: list[set[int]] = []
    batches = -(-epoch_size(N, optim) // optim.batch_size)
    for e in range(0, len(per_batch), batches):
        chunk = [i for b in per_batch[e : e + batches] for i in b]
        assert len(chunk) == len(set(chunk)), "a window twice in one epoch"
        epochs.append(set(chunk))
    return net, epochs


PLAIN = OptimConfig(
    optimizer="adam",
    batch_size=32,
    max_epochs=4,
    patience=None,
    val_fraction=0.0,
    input_noise_std=0.0,
    batch_shards=1,
)


def test_each_epoch_trains_on_the_budget_a_fresh_random_subset() -> None:
    _, epochs = fit(replace(PLAIN, epoch_windows=100))
    assert len(epochs) == 4 and all(len(e) == 100 for e in epochs)
    assert len({frozenset(e) for e in epochs}) == 4  # a new draw every epoch
    assert len(set().union(*epochs)) > 200  # ... over the whole training part
    _, full = fit(replace(PLAIN, epoch_windows=None))
    assert all(e == set(range(N)) for e in full)


def test_the_budget_is_reproducible_and_seeded() -> None:
    a, ea = fit(replace(PLAIN, epoch_windows=100))
    b, eb = fit(replace(PLAIN, epoch_windows=100))
    c, ec = fit(replace(PLAIN, epoch_windows=100), seed=1)
    assert ea == eb and ea != ec
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert not torch.equal(a.head.weight, c.head.weight)


def test_a_budget_covering_the_data_changes_nothing() -> None:
    a, ea = fit(replace(PLAIN, epoch_windows=None, val_windows=None), val=True)
    b, eb = fit(replace(PLAIN, epoch_windows=N, val_windows=100), val=True)
    assert ea == eb
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_validation_subset_is_evenly_spaced_and_fixed() -> None:
    assert np.array_equal(validation_subset(50, 100), np.arange(50))
    assert np.array_equal(validation_subset(50, None), np.arange(50))
    keep = validation_subset(10_000, 4096)
    assert len(keep) == 4096 and keep[0] == 0 and keep[-1] == 9999
    assert (np.diff(keep) >= 2).all() and (np.diff(keep) <= 3).all()
    assert np.array_equal(keep, validation_subset(10_000, 4096))


def test_validation_with_a_subset_scores_only_those_windows() -> None:
    x, y, w = data()
    losses = []
    for limit in (None, 10):
        seed_everything(0)
        net = Recorder()
        optim = replace(PLAIN, max_epochs=1, patience=1, val_fraction=0.1, val_windows=limit)
        log = fit_torch(net, x, y, w, (x[:100], y[:100], w[:100]), optim=optim, seed=0, threads=1)
        losses.append(log.val_losses[0])
    keep = validation_subset(100, 10)
    seed_everything(0)
    net = Recorder()
    optim = replace(PLAIN, max_epochs=1, patience=1, val_fraction=0.1, val_windows=None)
    sub = fit_torch(net, x, y, w, (x[keep], y[keep], w[keep]), optim=optim, seed=0, threads=1)
    assert losses[1] == pytest.approx(sub.val_losses[0], rel=1e-6)
    assert losses[0] != pytest.approx(losses[1], rel=1e-6)


def lstm_fit(optim: OptimConfig, threads: int, epochs: int = 2) -> LSTMNet:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(200, 12, 4)).astype(np.float32)
    y = np.stack([x[:, -3:, 0].mean(axis=1), x[:, :, 2].mean(axis=1)], axis=1).astype(np.float32)
    w = rng.uniform(0.5, 2.0, size=200)
    seed_everything(0)
    net = LSTMNet(LSTMConfig(hidden=8), 4)
    val = (x[:40], y[:40], w[:40])
    fit_torch(net, x, y, w, val, optim=replace(optim, max_epochs=epochs), seed=0, threads=threads)
    return net


def test_batch_shards_give_the_same_weights_on_any_number_of_threads() -> None:
    sharded = replace(DEFAULT_OPTIM, batch_size=32, batch_shards=3)
    a, b, c = lstm_fit(sharded, 1), lstm_fit(sharded, 2), lstm_fit(sharded, 3)
    for pa, pb, pc in zip(a.parameters(), b.parameters(), c.parameters(), strict=True):
        assert torch.equal(pa, pb) and torch.equal(pa, pc)
    # ... and the training of the whole batch, to float rounding (one step: rounding cannot grow)
    whole = lstm_fit(replace(sharded, batch_shards=1), 2, epochs=1)
    one = lstm_fit(sharded, 2, epochs=1)
    for pw, po in zip(whole.parameters(), one.parameters(), strict=True):
        torch.testing.assert_close(pw, po, rtol=1e-4, atol=1e-5)


def test_the_fit_trains_the_same_whatever_threads_says() -> None:
    whole = replace(DEFAULT_OPTIM, batch_size=32, batch_shards=1)
    before = torch.get_num_threads()
    a, b = lstm_fit(whole, 1), lstm_fit(whole, 2)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert torch.get_num_threads() == before  # restored after the fit


def test_presets_and_old_checkpoints() -> None:
    assert DEFAULT_OPTIM.epoch_windows == 16384 and DEFAULT_OPTIM.val_windows == 4096
    assert DEFAULT_OPTIM.batch_shards == 1
    assert PAPER_OPTIM.epoch_windows is None and PAPER_OPTIM.val_windows is None  # the paper's epochs
    assert PAPER_OPTIM.batch_shards == 1
    new = TrainConfig(model="lstm").resolved()
    assert TrainConfig.from_dict(new.as_dict()) == new
    old = new.as_dict()
    for name in ("epoch_windows", "val_windows", "batch_shards"):
        del old["optim"][name]  # a checkpoint written before these existed
    read = TrainConfig.from_dict(old).optim
    assert read is not None and read.epoch_windows is None and read.val_windows is None
    assert read.batch_shards == 1
    with pytest.raises(ValueError, match="batch_shards"):
        OptimConfig(batch_size=4, batch_shards=5)
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="epoch_windows"):
            OptimConfig(epoch_windows=bad)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="val_windows"):
            OptimConfig(val_windows=bad)  # type: ignore[arg-type]
