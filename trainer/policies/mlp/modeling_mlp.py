"""The MLP as a torch module (for training) and its export to plain arrays (for the checkpoint)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from trainer.policies.base import Tensors
from trainer.policies.mlp.configuration_mlp import MLPConfig


class MLPNet(nn.Module):
    """Flattened window → ``Linear`` → ReLU/tanh → ``Linear`` → normalized ``(v, omega)``."""

    def __init__(self, config: MLPConfig, n_inputs: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(n_inputs, config.hidden)
        self.act: nn.Module = nn.ReLU() if config.activation == "relu" else nn.Tanh()
        self.fc2 = nn.Linear(config.hidden, 2)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.fc2(self.act(self.fc1(windows.flatten(1))))
        return out


def export_mlp(net: MLPNet) -> Tensors:
    return {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}


def mlp_from_tensors(config: MLPConfig, tensors: Tensors) -> MLPNet:
    net = MLPNet(config, int(tensors["fc1.weight"].shape[1]))
    net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in tensors.items()})
    return net
