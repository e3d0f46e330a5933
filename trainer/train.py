"""``train``: sessions in, a trained model and its Table I figures out.

The steps, each in its own module:

1. pairs and windows from the sessions (:mod:`trainer.dataset`);
2. pair weights: ``dataset.weight`` (1 by default) times the ``weighting``'s (none / IWR / Sirius,
   :mod:`trainer.weighting`) times ``intervention_weight`` on intervention pairs; a pair of weight 0
   is left out before anything else, so weighting it 0 equals deleting it;
3. the chronological split with its gap (:mod:`trainer.split`), then the validation part for early
   stopping cut from the end of the training time the same way (torch models with ``patience``);
4. left-right mirroring of the part that is fitted (never of validation or test pairs);
5. the normalization fitted on that fitted part (:mod:`trainer.normalization`);
6. the fit (:mod:`trainer.fit_torch` for MLP and LSTM, :mod:`trainer.policies.svm.modeling_svm`);
7. the figures, computed with the numpy inference the checkpoint and the policy use: train and test
   MSE in the original units of ``(v, omega)``, averaged over both outputs like the paper's Table I,
   and the test MSE of the mean predictor (the training mean, always) for scale;
8. what the training pairs cover, with a warning for each gap (:mod:`trainer.coverage`).

The train MSE is over all training-time pairs (fitted and validation), without mirrored copies.
"""

from __future__ import annotations

import math
import os
import threading
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trainer.artifact import ModelArtifact, mse
from trainer.config import TrainConfig
from trainer.coverage import CoverageReport, coverage_report
from trainer.dataset import Dataset, build_dataset
from trainer.errors import DatasetError
from trainer.features import mirror_features, mirror_targets
from trainer.hardware import shared_hardware_seed
from trainer.normalization import Normalization
from trainer.pairs import F64, SOURCE_NAMES
from trainer.policies.base import Tensors
from trainer.progress import Progress, ProgressCallback
from trainer.split import Split, chronological_split, random_split
from trainer.weighting import pair_weights


@dataclass(eq=False)
class TrainResult:
    """A trained model with its figures. :func:`trainer.checkpoint.save_checkpoint` writes it to disk."""

    config: TrainConfig
    """Resolved: no ``None`` left (every preset value is explicit)."""
    artifact: ModelArtifact
    train_mse: float
    test_mse: float
    train_mse_v: float
    train_mse_omega: float
    test_mse_v: float
    test_mse_omega: float
    mean_predictor_test_mse: float
    """Test MSE of always answering the training pairs' mean command: what "learned nothing" scores."""
    n_train: int
    """Training-time pairs (fitted + validation)."""
    n_test: int
    n_val: int
    n_gap: int
    """Pairs left out between the parts so that no windows overlap."""
    n_fit: int
    """Samples the model was fitted on (mirrored copies included; capped for the SVM)."""
    seconds: float
    """Wall time of the whole run, data loading included."""
    fit_seconds: float
    epochs_run: int
    best_epoch: int
    train_losses: list[float]
    val_losses: list[float]
    stopped_early: bool
    diverged: bool
    mirrored: bool
    data: dict[str, Any]
    """Sessions, pair counts, dropped ticks, the mean following distance of the training pairs."""
    fit_info: dict[str, Any] = field(default_factory=dict)
    coverage: CoverageReport | None = None
    """What the training pairs cover and what they leave out (:mod:`trainer.coverage`)."""

    @property
    def mean_following_distance_m(self) -> float:
        value = self.data.get("mean_following_distance_m")
        return float(value) if value is not None else math.nan

    @property
    def mean_true_following_distance_m(self) -> float:
        value = self.data.get("mean_true_following_distance_m")
        return float(value) if value is not None else math.nan

    def metrics(self) -> dict[str, Any]:
        """The figures alone (what ``checkpoint.json`` keeps under ``metrics``)."""
        keys = (
            "train_mse",
            "test_mse",
            "train_mse_v",
            "train_mse_omega",
            "test_mse_v",
            "test_mse_omega",
            "mean_predictor_test_mse",
            "n_train",
            "n_test",
            "n_val",
            "n_gap",
            "n_fit",
            "seconds",
            "fit_seconds",
            "epochs_run",
            "best_epoch",
            "stopped_early",
            "diverged",
            "mirrored",
        )
        out = {k: _jsonable(getattr(self, k)) for k in keys}
        out["train_losses"] = [_jsonable(v) for v in self.train_losses]
        out["val_losses"] = [_jsonable(v) for v in self.val_losses]
        out["fit_info"] = self.fit_info
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary: model, inputs, preset, the metrics, and the data summary."""
        return {
            "model": self.config.model,
            "inputs": self.config.inputs,
            "preset": self.config.preset,
            "window": self.config.window,
            "seed": self.config.seed,
            **self.metrics(),
            "mean_following_distance_m": _jsonable(self.mean_following_distance_m),
            "data": self.data,
            "coverage": self.coverage.as_dict() if self.coverage is not None else None,
            "config": self.config.as_dict(),
        }


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def train(
    sessions: Sequence[str | os.PathLike[str]],
    config: TrainConfig | None = None,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
    *,
    threads: int | None = None,
    device: str = "cpu",
) -> TrainResult:
    """Train one model on the human-driven ticks of ``sessions``.

    ``progress`` gets a :class:`~trainer.progress.Progress` after every epoch; setting ``cancel`` stops
    at the next batch with :class:`~trainer.errors.TrainingCancelledError`. ``threads``: torch's
    threads for the fit (default every core; fewer beside a live loop). ``device``: ``cpu``, ``cuda`` or
    ``auto`` for the torch models (:data:`trainer.config.DeviceName`; the SVM ignores it). Raises
    :class:`~trainer.errors.DatasetError` for unusable sessions.
    """
    started = time.perf_counter()
    cfg = (config or TrainConfig()).resolved()
    dataset = build_dataset(sessions, cfg.dataset_config())
    return train_on(
        dataset, cfg, progress=progress, cancel=cancel, started=started, threads=threads, device=device
    )


def train_on(
    dataset: Dataset,
    config: TrainConfig,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
    *,
    started: float | None = None,
    threads: int | None = None,
    device: str = "cpu",
) -> TrainResult:
    """:func:`train` on a dataset already built (set ``dataset.weight`` for custom pair weights)."""
    t0 = time.perf_counter() if started is None else started
    cfg = config.resolved()
    wanted = cfg.dataset_config()
    if dataset.config != wanted:
        raise ValueError(f"the dataset was built with {dataset.config}, but the config needs {wanted}")
    assert cfg.optim is not None and cfg.svm is not None and cfg.window is not None
    weights = (
        np.asarray(dataset.weight, dtype=np.float64)
        * pair_weights(dataset, cfg.weighting, cfg.sirius)
        * np.where(dataset.intervention, cfg.intervention_weight, 1.0)
    )
    if (weights < 0).any() or not np.isfinite(weights).all():
        raise ValueError("pair weights must be finite and >= 0")
    pool = np.flatnonzero(weights > 0)
    split = _split(dataset, cfg, pool)
    fit_idx, val_idx = split.train, np.empty(0, np.int64)
    if cfg.model != "svm" and cfg.optim.patience is not None:
        inner = _split(dataset, cfg, split.train, fraction=cfg.optim.val_fraction)
        fit_idx, val_idx = inner.train, inner.test
    if len(fit_idx) < 2 or len(split.test) < 1:
        raise DatasetError(
            "",
            f"too few pairs to train and test: {len(pool)} usable, {len(fit_idx)} to fit, "
            f"{len(split.test)} to test",
        )

    x_fit, y_fit, w_fit = dataset.windows(fit_idx), dataset.target[fit_idx], weights[fit_idx]
    mirrored = bool(cfg.mirror) and _mirror_allowed(dataset, fit_idx)
    if mirrored:
        x_fit = np.concatenate([x_fit, mirror_features(x_fit, cfg.inputs)])
        y_fit = np.concatenate([y_fit, mirror_targets(y_fit)])
        w_fit = np.concatenate([w_fit, w_fit])
    norm = Normalization.fit(x_fit, y_fit)
    xn, yn = norm.x(x_fit), norm.y(y_fit)
    fit_started = time.perf_counter()
    tensors, log, info = _fit_model(
        cfg,
        dataset,
        norm=norm,
        xn=xn,
        yn=yn,
        w_fit=w_fit,
        val_idx=val_idx,
        weights=weights,
        progress=progress,
        cancel=cancel,
        threads=threads,
        device=device,
    )
    fit_seconds = time.perf_counter() - fit_started

    artifact = ModelArtifact(cfg.model, cfg.model_config, tensors, dataset.config, norm)
    train_m = mse(_predict(artifact, dataset, split.train), dataset.target[split.train])
    test_m = mse(_predict(artifact, dataset, split.test), dataset.target[split.test])
    mean_cmd = dataset.target[split.train].astype(np.float64).mean(axis=0)
    baseline = mse(np.broadcast_to(mean_cmd, (len(split.test), 2)), dataset.target[split.test])
    return TrainResult(
        config=cfg,
        artifact=artifact,
        train_mse=train_m["mse"],
        test_mse=test_m["mse"],
        train_mse_v=train_m["mse_v"],
        train_mse_omega=train_m["mse_omega"],
        test_mse_v=test_m["mse_v"],
        test_mse_omega=test_m["mse_omega"],
        mean_predictor_test_mse=baseline["mse"],
        n_train=len(split.train),
        n_test=len(split.test),
        n_val=len(val_idx),
        n_gap=len(split.gap),
        n_fit=int(info.get("n_fit", len(x_fit))),
        seconds=time.perf_counter() - t0,
        fit_seconds=fit_seconds,
        epochs_run=int(log.get("epochs_run", 0)),
        best_epoch=int(log.get("best_epoch", 0)),
        train_losses=list(log.get("train_losses", [])),
        val_losses=list(log.get("val_losses", [])),
        stopped_early=bool(log.get("stopped_early", False)),
        diverged=bool(log.get("diverged", False)),
        mirrored=mirrored,
        data=data_summary(dataset, split, weights),
        fit_info=info,
        coverage=coverage_report(dataset, split.train, mirrored=mirrored),
    )


_PREDICT_CHUNK = 256
"""Windows per call of the numpy inference behind the figures. In one call the LSTM's input projection
of every window, ``(n, 100, 128)`` floats, is 3.6 GB on 30 minutes of demonstrations and leaves the
cache: the figures took 30 s there, 5 s in chunks of 256 (the same numbers to float rounding)."""


def _predict(artifact: ModelArtifact, dataset: Dataset, idx: Any) -> F64:
    out = np.empty((len(idx), 2))
    for lo in range(0, len(idx), _PREDICT_CHUNK):
        part = idx[lo : lo + _PREDICT_CHUNK]
        out[lo : lo + len(part)] = artifact.predict(dataset.windows(part))
    return out


def _split(dataset: Dataset, cfg: TrainConfig, within: Any, fraction: float | None = None) -> Split:
    f = cfg.test_fraction if fraction is None else fraction
    if cfg.split == "random":
        return random_split(dataset, f, cfg.seed, within=within)
    blocks = cfg.test_blocks if fraction is None else 1
    return chronological_split(dataset, f, blocks=blocks, within=within)


def _mirror_allowed(dataset: Dataset, idx: Any) -> bool:
    used = {int(s) for s in np.unique(dataset.session[idx])}
    lopsided = [dataset.sessions[s].name for s in sorted(used) if dataset.sessions[s].mirror_ok is False]
    if lopsided:
        warnings.warn(
            f"not mirroring: the radio mounts of {', '.join(lopsided)} are not left-right symmetric, "
            "so a mirrored demonstration would not be one",
            stacklevel=3,
        )
        return False
    return True


def _fit_model(
    cfg: TrainConfig,
    dataset: Dataset,
    *,
    norm: Normalization,
    xn: Any,
    yn: Any,
    w_fit: Any,
    val_idx: Any,
    weights: Any,
    progress: ProgressCallback | None,
    cancel: threading.Event | None,
    threads: int | None,
    device: str = "cpu",
) -> tuple[Tensors, dict[str, Any], dict[str, Any]]:
    """Fit the configured family on normalized data; returns (arrays, training log, fit facts)."""
    assert cfg.optim is not None and cfg.svm is not None and cfg.window is not None
    if cfg.model == "svm":
        from trainer.policies.svm.modeling_svm import fit_svm

        started = time.perf_counter()

        def on_output(k: int, seconds: float) -> None:
            if progress is not None:
                elapsed = time.perf_counter() - started
                progress(Progress(k + 1, 2, None, None, elapsed, elapsed / (k + 1) * (1 - k)))

        tensors, info = fit_svm(
            cfg.svm, xn.reshape(len(xn), -1), yn, w_fit, on_output=on_output, cancel=cancel
        )
        return tensors, {}, info

    from trainer.fit_torch import fit_torch, resolve_device, seed_everything

    val = None
    if len(val_idx):
        val = (norm.x(dataset.windows(val_idx)), norm.y(dataset.target[val_idx]), weights[val_idx])
    seed_everything(cfg.seed)
    fit_args: dict[str, Any] = {
        "optim": cfg.optim,
        "seed": cfg.seed,
        "progress": progress,
        "cancel": cancel,
        "threads": threads,
        "device": resolve_device(device),
    }
    n_features = len(dataset.config.features)
    if cfg.model == "mlp":
        from trainer.policies.mlp.modeling_mlp import MLPNet, export_mlp

        mlp = MLPNet(cfg.mlp, cfg.window * n_features)
        log = fit_torch(mlp, xn, yn, w_fit, val, **fit_args)
        tensors = export_mlp(mlp)
    else:
        from trainer.policies.lstm.modeling_lstm import LSTMNet, export_lstm

        lstm = LSTMNet(cfg.lstm, n_features)
        log = fit_torch(lstm, xn, yn, w_fit, val, **fit_args)
        tensors = export_lstm(lstm)
    return tensors, log.__dict__.copy(), {"n_fit": len(xn)}


def data_summary(dataset: Dataset, split: Split, weights: F64 | None = None) -> dict[str, Any]:
    """Per session: path, name, ticks, pairs, train/test pairs, drops, radios; overall: the following
    distance, per source of pairs (demonstration, intervention, policy) how many and their weight, and
    the hardware seed of the radios every session trained on shares (``None``: no one seed)."""
    sessions = []
    for i, s in enumerate(dataset.sessions):
        report = s.report.as_dict()
        report["train_pairs"] = int((dataset.session[split.train] == i).sum())
        report["test_pairs"] = int((dataset.session[split.test] == i).sum())
        sessions.append(report)
    distance = dataset.mean_following_distance(split.train)
    true_distance = dataset.mean_following_distance(split.train, truth=True)
    return {
        "sessions": sessions,
        "ticks": sum(s.report.ticks for s in dataset.sessions),
        "pairs": len(dataset),
        "dropped": dataset.dropped(),
        "by_source": _by_source(dataset, weights),
        "mean_following_distance_m": distance if math.isfinite(distance) else None,
        "mean_true_following_distance_m": true_distance if math.isfinite(true_distance) else None,
        "hardware_seed": shared_hardware_seed(
            [
                s.report.hardware
                for s, row in zip(dataset.sessions, sessions, strict=True)
                if row["train_pairs"]
            ]
        ),
    }


def _by_source(dataset: Dataset, weights: F64 | None) -> dict[str, dict[str, float]]:
    """Pairs and weights per source: how much the interventions counted (see trainer.weighting)."""
    w = np.ones(len(dataset)) if weights is None else weights
    out: dict[str, dict[str, float]] = {}
    for name, code in SOURCE_NAMES.items():
        rows = dataset.source == code
        used = rows & (w > 0)
        out[name] = {
            "pairs": int(rows.sum()),
            "used": int(used.sum()),
            "mean_weight": float(w[used].mean()) if used.any() else 0.0,
            "weight_share": float(w[used].sum() / w.sum()) if w.sum() > 0 else 0.0,
        }
    return out


__all__ = ["TrainResult", "data_summary", "train", "train_on"]
