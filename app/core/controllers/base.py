"""The controller interface shared by the baseline, the synthetic demonstrator and learned policies.

A controller maps the radios' observation on each tick to a velocity command. It may keep state
(filters, an LSTM's hidden state), which ``reset`` clears at the start of a run or after a gap. The
protocol is structural, so ``trainer`` implements it without importing ``app``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from recorder.model import Command, Observation


@runtime_checkable
class Controller(Protocol):
    def reset(self) -> None: ...

    def step(self, observation: Observation) -> Command: ...
