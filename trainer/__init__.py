"""Learning follow-me from demonstrations: datasets, models, training, checkpoints, the runtime policy.

The layers, lowest first (nothing imports a layer above it; ``trainer`` reads ``recorder``, never ``app``):

``errors``         ``DatasetError``, ``CheckpointError``, ``TrainingCancelledError``
``features``       input sets R / A / RA, feature order, the usability rule, mirroring
``segments``       gaps and dropouts: where windows may not reach across
``dataset``        sessions → (window, human command) pairs; padding, drop report
``split``          chronological train / test split with a window's gap; the leaky random split
``coverage``       what the training pairs cover (ranges, bearings, speeds, turns, stops), with warnings
``normalization``  per-feature / per-output standardisation fitted on training pairs
``policies``       the model families ``mlp``, ``lstm``, ``svm``: config, training, numpy inference
``config``         ``TrainConfig`` and the ``paper`` / ``default`` presets
``artifact``       a trained model as arrays plus its input rules
``fit_torch``      the torch training loop (MLP, LSTM)
``train``          ``train(sessions, config) -> TrainResult``
``checkpoint``     ``save_checkpoint`` / ``load_checkpoint``: a directory of JSON + safetensors
``policy``         ``PolicyController``: a checkpoint as a 50 Hz controller, numpy only
``evaluate``       ``evaluate_offline``: Table I figures of a checkpoint on sessions

``docs/training.md`` describes the rules, the presets, the checkpoint format and the measured latency.
Names are imported on first use (PEP 562): ``from trainer import PolicyController`` loads neither
torch nor scikit-learn, which only training needs.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from trainer.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
    from trainer.config import OptimConfig, TrainConfig
    from trainer.coverage import CoverageReport, coverage_report
    from trainer.dataset import Dataset, DatasetConfig, SessionReport, build_dataset
    from trainer.errors import CheckpointError, DatasetError, TrainerError, TrainingCancelledError
    from trainer.evaluate import evaluate_offline
    from trainer.policies import LSTMConfig, MLPConfig, SVMConfig
    from trainer.policy import PolicyController, PolicyLimits
    from trainer.progress import Progress, tqdm_progress
    from trainer.train import TrainResult, train, train_on

_EXPORTS = {
    "Checkpoint": "trainer.checkpoint",
    "load_checkpoint": "trainer.checkpoint",
    "save_checkpoint": "trainer.checkpoint",
    "OptimConfig": "trainer.config",
    "TrainConfig": "trainer.config",
    "CoverageReport": "trainer.coverage",
    "coverage_report": "trainer.coverage",
    "Dataset": "trainer.dataset",
    "DatasetConfig": "trainer.dataset",
    "SessionReport": "trainer.dataset",
    "build_dataset": "trainer.dataset",
    "CheckpointError": "trainer.errors",
    "DatasetError": "trainer.errors",
    "TrainerError": "trainer.errors",
    "TrainingCancelledError": "trainer.errors",
    "evaluate_offline": "trainer.evaluate",
    "LSTMConfig": "trainer.policies",
    "MLPConfig": "trainer.policies",
    "SVMConfig": "trainer.policies",
    "PolicyController": "trainer.policy",
    "PolicyLimits": "trainer.policy",
    "Progress": "trainer.progress",
    "tqdm_progress": "trainer.progress",
    "TrainResult": "trainer.train",
    "train": "trainer.train",
    "train_on": "trainer.train",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'trainer' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = [
    "Checkpoint",
    "CheckpointError",
    "CoverageReport",
    "Dataset",
    "DatasetConfig",
    "DatasetError",
    "LSTMConfig",
    "MLPConfig",
    "OptimConfig",
    "PolicyController",
    "PolicyLimits",
    "Progress",
    "SVMConfig",
    "SessionReport",
    "TrainConfig",
    "TrainResult",
    "TrainerError",
    "TrainingCancelledError",
    "build_dataset",
    "coverage_report",
    "evaluate_offline",
    "load_checkpoint",
    "save_checkpoint",
    "tqdm_progress",
    "train",
    "train_on",
]
