"""The player's controls (time slider, play / pause, speed, step) and the readout of the tick shown."""

from __future__ import annotations

import math
from typing import Any

import viser

from app.review.library import duration_text
from app.review.session import ReviewSession
from app.ui.review.player import SPEEDS, Player
from app.ui.status import flag_names
from recorder.model import TICK_RATE_HZ, Mode, TickFlag

_STEPS = {"−1 s": -round(TICK_RATE_HZ), "−1 tick": -1, "+1 tick": 1, "+1 s": round(TICK_RATE_HZ)}


def _speed_label(speed: float) -> str:
    return f"{speed:g}×"


def _command(v: float, omega: float) -> str:
    if not (math.isfinite(v) and math.isfinite(omega)):
        return "–"
    return f"{v:+.2f} m/s, {omega:+.2f} rad/s"


def tick_readout(review: ReviewSession, row: int) -> str:
    a = review.arrays
    try:
        mode = Mode(int(a.mode[row])).name.lower()
    except ValueError:
        mode = str(int(a.mode[row]))
    flags = ", ".join(flag_names(TickFlag(int(a.flags[row])))) or "none"
    human = _command(*a.human[row]) if a.human_valid[row] else "–"
    policy = _command(*a.controller[row]) if a.controller_valid[row] else "–"
    distance = review.series.distance_m[row]
    offset = review.series.angle_offset_deg[row]
    geometry = (
        f"{distance:.2f} m, {offset:+.1f}°" if math.isfinite(distance) and math.isfinite(offset) else "–"
    )
    return (
        f"**{duration_text(float(a.t[row]))}** / {duration_text(review.duration_s)}"
        f" · tick {int(a.index[row])}"
        f" · **{mode}**{' · intervention' if a.intervention[row] else ''}\n\n"
        f"applied {_command(*a.applied[row])} · human {human} · policy {policy}\n\n"
        f"leader {geometry} · flags: {flags}"
    )


class PlayerControls:
    def __init__(self, server: viser.ViserServer, player: Player) -> None:
        self.player = player
        gui = server.gui
        self.folder = gui.add_folder("Player")
        with self.folder:
            self.time = gui.add_slider(
                "Time (s)", min=0.0, max=1.0, step=0.02, initial_value=0.0, disabled=True
            )
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.speed = gui.add_dropdown(
                "Speed", tuple(_speed_label(s) for s in SPEEDS), initial_value=_speed_label(1.0)
            )
            self.step = gui.add_button_group("Step", tuple(_STEPS))
            self.readout = gui.add_markdown("*Open a session from the library.*")
        self.review: ReviewSession | None = None
        self.time.on_update(self._on_time)
        self.play.on_click(lambda _: self._toggle())
        self.speed.on_update(lambda _: player.set_speed(float(self.speed.value.rstrip("×"))))
        self.step.on_click(lambda event: player.step(_STEPS[event.target.value]))

    def load(self, review: ReviewSession) -> None:
        self.review = review
        self.time.max = max(review.duration_s, 0.02)
        self.time.value = 0.0  # type: ignore[misc]
        self.time.disabled = False
        self.play.disabled = False

    def _on_time(self, event: viser.GuiEvent[Any]) -> None:
        if event.client_id is None or self.review is None:
            return  # the player moved the slider itself
        self.player.seek_row(self.review.row_at(float(self.time.value)))

    def _toggle(self) -> None:
        self.player.play(not self.player.playing)
        self.show_state()

    def show_state(self) -> None:
        playing = self.player.playing
        label = "Pause" if playing else "Play"
        if self.play.label != label:
            self.play.label = label
            self.play.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def show(self, row: int) -> None:
        review = self.review
        if review is None:
            return
        self.time.value = round(review.t_of(row), 2)  # type: ignore[misc]
        self.readout.content = tick_readout(review, row)
        self.show_state()


__all__ = ["PlayerControls", "tick_readout"]
