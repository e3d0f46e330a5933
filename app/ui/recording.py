"""Recording panel: session name, operator notes, practice recoveries, start / stop, this run's sessions.

"Practice recoveries" (off by default, ``--practice`` starts it on) makes the chair drift a little
while the operator drives in manual or shadow (:mod:`app.core.practice`, inside the safety layer's limits),
so the demonstrations recorded show how to correct a drift, as the simulator's perturbed ones do.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import viser

from app.ui.core_client import CoreRecording

PRACTICE_LABEL = "Practice recoveries"
PRACTICE_HINT = "The chair drifts a little while you drive; correct it, and the policy learns how to recover."


class RecordingPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        recording: CoreRecording,
        save_last: Callable[[str], Path],
        set_practice: Callable[[bool], None] | None = None,
        practice_on: bool = False,
    ) -> None:
        self.recording = recording
        self._save_last = save_last
        gui = server.gui
        with gui.add_folder("Recording"):
            self.name = gui.add_text("Session name", initial_value="")
            self.notes = gui.add_text("Notes", initial_value="", multiline=True)
            self.practice = gui.add_checkbox(
                PRACTICE_LABEL, initial_value=practice_on, disabled=set_practice is None, hint=PRACTICE_HINT
            )
            self.practice_hint = gui.add_markdown(f"_{PRACTICE_HINT}_")
            self.button = gui.add_button("Start recording", color="green", icon=viser.Icon.PLAYER_RECORD)
            self.save_last = gui.add_button(
                "Save the last 60 s", hint="Nobody pressed record? Keep it anyway"
            )
            self.message = gui.add_markdown("")
            self.listing = gui.add_markdown("_No sessions recorded in this run yet._")
        self.button.on_click(lambda _: self._toggle())
        self.save_last.on_click(lambda _: self._on_save_last())
        self.notes.on_update(lambda _: self.recording.set_notes(self.notes.value))
        if set_practice is not None:
            self.practice.on_update(lambda _: set_practice(bool(self.practice.value)))

    def _toggle(self) -> None:
        try:
            if self.recording.recording:
                session = self.recording.stop()
                self.message.content = (
                    f"Saved `{session.path.name}`"
                    + (f" — **writer failed:** {session.error}" if session.error else "")
                    if session is not None
                    else ""
                )
            else:
                path = self.recording.start(self.name.value, self.notes.value)
                self.message.content = f"Recording to `{path}`"
        except (OSError, RuntimeError) as exc:
            self.message.content = f"**Could not record:** {exc}"
        self._refresh()

    def _on_save_last(self) -> None:
        try:
            path = self._save_last(self.name.value)
        except (OSError, ValueError, RuntimeError) as exc:  # RuntimeError: the core is gone
            self.message.content = f"**Could not save:** {exc}"
            return
        self.message.content = f"Saved the last 60 s to `{path}`"

    def _refresh(self) -> None:
        recording = self.recording.recording
        self.button.label = "Stop recording" if recording else "Start recording"
        self.button.color = "red" if recording else "green"
        sessions = self.recording.sessions
        if sessions:
            lines = ["| session | started | duration |", "|---|---|---|"]
            for s in reversed(sessions):
                started = time.strftime("%H:%M:%S", time.localtime(s.started))
                lines.append(f"| {s.path.name} | {started} | {s.duration_s:.1f} s |")
            self.listing.content = "\n".join(lines)

    def update(self) -> None:
        want = "Stop recording" if self.recording.recording else "Start recording"
        if self.button.label != want:
            self._refresh()


__all__ = ["PRACTICE_HINT", "PRACTICE_LABEL", "RecordingPanel"]
