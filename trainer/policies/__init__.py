"""The model families, one folder each (LeRobot's ``policies/<name>/`` shape, kept short).

Each folder has ``configuration_<name>.py`` (a frozen dataclass of the model's shape and fit settings),
``modeling_<name>.py`` (training: torch or scikit-learn, imported only when training) and
``numpy_<name>.py`` (inference from the checkpoint's arrays, the only part the runtime policy loads).
This module maps a family's name onto those parts without importing torch or scikit-learn.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Literal, get_args

from trainer.policies.base import NumpyModel, Tensors
from trainer.policies.lstm.configuration_lstm import LSTMConfig
from trainer.policies.lstm.numpy_lstm import NumpyLSTM, lstm_shapes
from trainer.policies.mlp.configuration_mlp import MLPConfig
from trainer.policies.mlp.numpy_mlp import NumpyMLP, mlp_shapes
from trainer.policies.svm.configuration_svm import SVMConfig
from trainer.policies.svm.numpy_svm import NumpySVM, svm_shapes

ModelName = Literal["mlp", "lstm", "svm"]
MODELS: tuple[ModelName, ...] = get_args(ModelName)
ModelConfig = MLPConfig | LSTMConfig | SVMConfig
_CONFIG_TYPES: dict[str, type[MLPConfig] | type[LSTMConfig] | type[SVMConfig]] = {
    "mlp": MLPConfig,
    "lstm": LSTMConfig,
    "svm": SVMConfig,
}


def check_model(name: str) -> ModelName:
    for m in MODELS:
        if name == m:
            return m
    raise ValueError(f"unknown model {name!r}; expected one of {', '.join(MODELS)}")


def model_config_from_dict(model: ModelName, data: Mapping[str, Any]) -> ModelConfig:
    """Rebuild a family's config from its ``dataclasses.asdict`` form (unknown keys are an error)."""
    cls = _CONFIG_TYPES[model]
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"unknown {model} config keys: {', '.join(unknown)}")
    return cls(**dict(data))


def expected_shapes(
    model: ModelName, config: ModelConfig, tensors: Tensors, window: int, n_features: int
) -> dict[str, tuple[int, ...]]:
    """The arrays a checkpoint of this model must hold, with their shapes."""
    if model == "mlp" and isinstance(config, MLPConfig):
        return mlp_shapes(config, window * n_features)
    if model == "lstm" and isinstance(config, LSTMConfig):
        return lstm_shapes(config, n_features)
    if model == "svm" and isinstance(config, SVMConfig):
        return svm_shapes(tensors, window * n_features)
    raise ValueError(f"config {type(config).__name__} does not belong to model {model}")


def numpy_model(
    model: ModelName, config: ModelConfig, tensors: Tensors, window: int, n_features: int
) -> NumpyModel:
    """The family's numpy inference over ``tensors`` (shapes already checked)."""
    if isinstance(config, MLPConfig):
        return NumpyMLP(config, tensors, window, n_features)
    if isinstance(config, LSTMConfig):
        return NumpyLSTM(config, tensors, window, n_features)
    return NumpySVM(config, tensors, window, n_features)


__all__ = [
    "MODELS",
    "LSTMConfig",
    "MLPConfig",
    "ModelConfig",
    "ModelName",
    "NumpyModel",
    "SVMConfig",
    "check_model",
    "expected_shapes",
    "model_config_from_dict",
    "numpy_model",
]
