"""Live plots (uPlot, drawn in the browser): the radios' ranges and angles, and the commands, last 10 s.

Sent at a few hertz, not every tick: each update carries the whole window (500 points per series),
and an operator reads trends here, not single ticks (the scene shows the present).
"""

from __future__ import annotations

import numpy as np
import viser
from viser import uplot

from app.ui.state import History, LiveState


def _series(label: str, colour: str, scale: str = "y") -> uplot.Series:
    return uplot.Series(label=label, stroke=colour, width=1.5, scale=scale)


class PlotsPanel:
    def __init__(self, server: viser.ViserServer, state: LiveState) -> None:
        self.state = state
        history = state.history()
        with server.gui.add_folder("Plots (last 10 s)"):
            self.radios = server.gui.add_uplot(
                data=self._radio_data(history),
                series=(
                    uplot.Series(label="t (s)"),
                    _series("r1 (m)", "#1f77b4"),
                    _series("r2 (m)", "#2ca02c"),
                    _series("a1 (°)", "#ff7f0e", "deg"),
                    _series("a2 (°)", "#d62728", "deg"),
                ),
                scales={
                    "x": uplot.Scale(time=False),
                    "y": uplot.Scale(auto=True),
                    "deg": uplot.Scale(auto=True),
                },
                axes=(
                    uplot.Axis(),
                    uplot.Axis(scale="y", label="m"),
                    uplot.Axis(scale="deg", side=1, label="°"),
                ),
                title="UWB",
                aspect=1.6,
            )
            self.commands = server.gui.add_uplot(
                data=self._command_data(history),
                series=(
                    uplot.Series(label="t (s)"),
                    _series("v applied", "#1f77b4"),
                    _series("ω applied", "#ff7f0e"),
                    _series("v human", "#9ecae1"),
                    _series("ω human", "#fdd0a2"),
                    _series("v policy", "#2ca02c"),
                    _series("ω policy", "#d62728"),
                ),
                scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)},
                title="Commands (m/s, rad/s)",
                aspect=1.6,
            )

    @staticmethod
    def _radio_data(h: History) -> tuple[np.ndarray, ...]:
        return (h.t, h.r1, h.r2, np.degrees(h.a1), np.degrees(h.a2))

    @staticmethod
    def _command_data(h: History) -> tuple[np.ndarray, ...]:
        return (h.t, h.v, h.w, h.v_human, h.w_human, h.v_ctrl, h.w_ctrl)

    def update(self) -> None:
        history = self.state.history()
        if len(history.t) < 2:
            return
        self.radios.data = self._radio_data(history)
        self.commands.data = self._command_data(history)


__all__ = ["PlotsPanel"]
