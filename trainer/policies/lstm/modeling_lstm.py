"""The LSTM as a torch module (for training) and its export to plain arrays (for the checkpoint)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from trainer.policies.base import Tensors
from trainer.policies.lstm.configuration_lstm import LSTMConfig


class LSTMNet(nn.Module):
    """``(n, W, F)`` → one-layer LSTM from a zero state → last hidden state → ``Linear`` → ``(v, omega)``."""

    def __init__(self, config: LSTMConfig, n_features: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(n_features, config.hidden, num_layers=1, batch_first=True)
        self.head = nn.Linear(config.hidden, 2)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        out, _ = self.lstm(windows)
        result: torch.Tensor = self.head(out[:, -1])
        return result


_NAMES = {
    "lstm.weight_ih": "lstm.weight_ih_l0",
    "lstm.weight_hh": "lstm.weight_hh_l0",
    "lstm.bias_ih": "lstm.bias_ih_l0",
    "lstm.bias_hh": "lstm.bias_hh_l0",
    "head.weight": "head.weight",
    "head.bias": "head.bias",
}


def export_lstm(net: LSTMNet) -> Tensors:
    state = net.state_dict()
    return {ours: state[theirs].detach().cpu().numpy().astype(np.float32) for ours, theirs in _NAMES.items()}


def lstm_from_tensors(config: LSTMConfig, tensors: Tensors) -> LSTMNet:
    net = LSTMNet(config, int(tensors["lstm.weight_ih"].shape[1]))
    net.load_state_dict(
        {theirs: torch.from_numpy(np.array(tensors[ours])) for ours, theirs in _NAMES.items()}
    )
    return net
