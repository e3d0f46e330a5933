"""The open session's events (a button each: click to go there) and its metrics."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import viser

from app.review.library import duration_text
from app.review.session import ReviewSession

MAX_EVENT_BUTTONS = 200
"""More events than this are summarised; the plots still mark every one."""


class EventsPanel:
    def __init__(self, server: viser.ViserServer, seek_row: Callable[[int], None]) -> None:
        self.server = server
        self.seek_row = seek_row
        self.folder = server.gui.add_folder("Events", expand_by_default=False)
        with self.folder:
            self.summary = server.gui.add_markdown("")
        self._buttons: list[viser.GuiButtonHandle] = []

    def load(self, review: ReviewSession) -> None:
        for button in self._buttons:
            button.remove()
        self._buttons = []
        events = review.events
        counts: dict[str, int] = {}
        for event in events:
            counts[event.kind] = counts.get(event.kind, 0) + 1
        text = ", ".join(f"{n} {kind.replace('_', ' ')}" for kind, n in counts.items()) or "no events"
        if len(events) > MAX_EVENT_BUTTONS:
            text += f" (the first {MAX_EVENT_BUTTONS} listed; the plots mark all)"
        self.summary.content = text
        with self.folder:
            for event in events[:MAX_EVENT_BUTTONS]:
                button = self.server.gui.add_button(f"{duration_text(event.t)} · {event.text}"[:80])
                button.on_click(self._go_to(event.row))
                self._buttons.append(button)

    def _go_to(self, row: int) -> Callable[[Any], None]:
        return lambda _: self.seek_row(row)


def _f(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def metrics_markdown(review: ReviewSession) -> str:
    m = review.metrics
    source = "ground truth" if m.geometry_source == "ground_truth" else "the radios (UWB)"
    lines = [
        f"Geometry from {source}; motion from {m.motion_source.replace('_', ' ')}.",
        "",
        "| figure | value |",
        "|---|---|",
        f"| angle MAE / max | {_f(m.angle_mae_deg)}° / {_f(m.angle_max_deg, 1)}° |",
        f"| distance mean (min–max) | {_f(m.distance_mean_m)} m "
        f"({_f(m.min_distance_m)}–{_f(m.max_distance_m)}) |",
        f"| speed mean ± sd | {_f(m.speed_mean)} ± {_f(m.speed_std)} m/s |",
        f"| accel / jerk RMS | {_f(m.accel_rms)} m/s² / {_f(m.jerk_rms, 1)} m/s³ |",
        f"| leader out of view | {_f(m.out_of_view_s, 1)} s |",
        f"| safety-stop ticks | {m.safety_stop_ticks} |",
        f"| interventions | {m.interventions} |",
    ]
    shadow = review.shadow
    if shadow is not None:
        lines += [
            "",
            "**Shadow** (the policy's predictions beside the human):",
            "",
            "| figure | value |",
            "|---|---|",
            f"| compared ticks | {shadow.compared:,} |",
            f"| MAE v / ω | {_f(shadow.mae_v, 3)} m/s / {_f(shadow.mae_omega, 3)} rad/s |",
            f"| agreement | {_f(100 * shadow.agreement, 1)} % |",
            f"| would have intervened | {shadow.would_intervene} |",
        ]
    return "\n".join(lines)


class MetricsPanel:
    def __init__(self, server: viser.ViserServer) -> None:
        with server.gui.add_folder("Metrics", expand_by_default=False):
            self.body = server.gui.add_markdown("*No session open.*")

    def load(self, review: ReviewSession) -> None:
        self.body.content = metrics_markdown(review)


__all__ = ["EventsPanel", "MetricsPanel", "metrics_markdown"]
