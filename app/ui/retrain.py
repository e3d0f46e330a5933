"""Retrain panel: pick sessions, model, inputs and weighting; one button; progress; promote; pick again.

Training runs in a child process (:mod:`app.ui.retraining`), so the loop keeps its ticks. When it is done
the new policy's offline test MSE is shown beside the current policy's, with what its demonstrations
cover and a warning for each gap (:mod:`trainer.coverage`), and it is loaded as the shadow candidate:
it predicts beside the operator and cannot drive until "Promote to drive".
Every policy trained is kept in the registry and can be loaded again from the list.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import viser

from app.ui.core_client import CoreClient
from app.ui.retraining import RetrainManager, RetrainRequest, RetrainStatus, todays_sessions
from recorder.labels import LabelsError, labels_path, load_labels
from recorder.model import Mode


def _mse(value: object) -> str:
    return f"{value:.4f}" if isinstance(value, float) and math.isfinite(value) else "–"


def sources_text(by_source: dict[str, Any]) -> str:
    """What the policy learned from: pairs per source and the interventions' share of the weight."""
    used = {name: d for name, d in by_source.items() if isinstance(d, dict) and d.get("used")}
    if not used:
        return ""
    parts = [f"{int(d['used']):,} {name}" for name, d in used.items()]
    text = "trained on " + ", ".join(parts) + " pairs"
    intervention = used.get("intervention")
    if intervention is not None:
        text += f"; interventions carry {100 * float(intervention['weight_share']):.0f} % of the weight"
    return text


def coverage_text(coverage: dict[str, Any]) -> str:
    """What the demonstrations cover, as markdown: the one-line summary, then each warning (what to
    record before trusting the policy) and each note (a gap that left-right mirroring fills)."""
    if not coverage:
        return ""
    text = f"**Coverage:** {coverage.get('summary', '')}."
    if warnings := [str(w) for w in coverage.get("warnings") or []]:
        text += "\n\n**Too narrow for the experiments:**\n\n" + "\n".join(f"- {w}" for w in warnings)
    else:
        text += " No warnings."
    if notes := [str(n) for n in coverage.get("notes") or []]:
        text += "\n\nNotes:\n\n" + "\n".join(f"- {n}" for n in notes)
    return text


def result_text(status: RetrainStatus, previous_mse: float | None, loaded: bool) -> str:
    """The panel's message after a retrain: the new test MSE beside the previous policy's, whether it
    was loaded, what it learned from, what review labels left out, and what its demonstrations cover."""
    text = (
        f"Done: `{Path(status.checkpoint).name}`, test MSE {_mse(status.metrics.get('test_mse'))} "
        f"(the previous policy: {_mse(previous_mse)}). "
        + (
            "Loaded as the shadow candidate."
            if loaded
            else "Not loaded while the policy drives: leave autonomous, then load it from the list."
        )
    )
    if sources := sources_text(status.by_source):
        text += f" It was {sources}."
    if status.excluded_ticks:
        text += f" {status.excluded_ticks} ticks were left out by review labels (exclude)."
    if coverage := coverage_text(status.coverage):
        text += "\n\n" + coverage
    return text


_LABEL_CACHE: dict[Path, tuple[tuple[int, int] | None, str]] = {}


def session_label(path: Path) -> str:
    """A session's checkbox label: its name, and how many segments review labels exclude.

    Asked 5 times a second in the live chair's process, so the labels file is read again only when it
    changed (a ``stat`` otherwise).
    """
    try:
        info = labels_path(path).stat()
        version: tuple[int, int] | None = (info.st_mtime_ns, info.st_size)
    except OSError:
        version = None
    cached = _LABEL_CACHE.get(path)
    if cached is not None and cached[0] == version:
        return cached[1]
    text = path.name
    if version is not None:
        try:
            excluded = len(load_labels(path).excluded)
        except LabelsError:
            text = f"{path.name} · labels unreadable (training it fails)"
        else:
            if excluded:
                text = f"{path.name} · {excluded} excluded segment{'s' if excluded > 1 else ''}"
    _LABEL_CACHE[path] = (version, text)
    return text


def current_test_mse(runtime: CoreClient) -> float | None:
    """The loaded policy's test MSE from its checkpoint (``None`` without one)."""
    if runtime.policy_dir is None:
        return None
    try:
        meta = json.loads((runtime.policy_dir / "checkpoint.json").read_text())
    except (OSError, ValueError):
        return None
    value = meta.get("metrics", {}).get("test_mse")
    return float(value) if isinstance(value, int | float) else None


class RetrainPanel:
    def __init__(self, server: viser.ViserServer, runtime: CoreClient, retraining: RetrainManager) -> None:
        self.runtime = runtime
        self.retraining = retraining
        self.server = server
        gui = server.gui
        with gui.add_folder("Retrain", expand_by_default=False):
            self.sessions_folder = gui.add_folder("Sessions (today's)")
            self.model = gui.add_dropdown("Model", options=("lstm", "mlp", "svm"), initial_value="lstm")
            self.inputs = gui.add_dropdown("Inputs", options=("RA", "R", "A"), initial_value="RA")
            self.weighting = gui.add_dropdown(
                "Weighting", options=("none", "iwr", "sirius"), initial_value="none"
            )
            self.button = gui.add_button("Retrain", color="blue")
            self.cancel = gui.add_button("Cancel", color="gray", visible=False)
            self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
            self.message = gui.add_markdown("")
            self.promote = gui.add_button("Promote to drive", color="orange", visible=False)
            self.policies = gui.add_dropdown("Trained policies", options=("–",), initial_value="–")
            self.load = gui.add_button("Load this policy")
        self._boxes: dict[str, viser.GuiCheckboxHandle] = {}
        self._previous_mse: float | None = None
        self.refresh_sessions()
        self.refresh_policies()
        self.button.on_click(lambda _: self._start())
        self.cancel.on_click(lambda _: self._cancel())
        self.promote.on_click(lambda _: self._promote())
        self.load.on_click(lambda _: self._load())

    def refresh_sessions(self) -> None:
        """One checkbox per session recorded today (new ones ticked), in the sessions folder."""
        for path in todays_sessions(self.runtime.config.sessions):
            key = str(path)
            label = session_label(path)
            if key not in self._boxes:
                with self.sessions_folder:
                    self._boxes[key] = self.server.gui.add_checkbox(label, initial_value=True)
            elif self._boxes[key].label != label:
                self._boxes[key].label = label

    def refresh_policies(self) -> None:
        names = tuple(e["path"] for e in self.retraining.registry.entries()) or ("–",)
        if tuple(self.policies.options) != names:
            self.policies.options = names

    def selected(self) -> tuple[str, ...]:
        return tuple(path for path, box in self._boxes.items() if box.value and Path(path).exists())

    def _start(self) -> None:
        request = RetrainRequest(
            sessions=self.selected(),
            model=self.model.value,
            inputs=self.inputs.value,
            weighting=self.weighting.value,
        )
        self._previous_mse = current_test_mse(self.runtime)
        try:
            self.retraining.start(request)
        except (RuntimeError, ValueError) as exc:
            self.message.content = f"**{exc}**"
            return
        what = f"{request.model} {request.inputs} ({request.weighting})"
        self.message.content = f"Training {what} on {len(request.sessions)} sessions…"

    def _cancel(self) -> None:
        self.retraining.cancel()

    def _promote(self) -> None:
        try:
            self.runtime.promote()
        except RuntimeError as exc:  # the core is gone
            self.message.content = f"**{exc}**"
            return
        self.message.content = "Promoted: the policy may drive (autonomous)."

    def _load(self) -> None:
        choice = self.policies.value
        if choice == "–":
            return
        try:
            self.runtime.load_policy(Path(choice), candidate=True, mode=Mode.SHADOW)
        except Exception as exc:  # a deleted or damaged checkpoint, or the policy is driving: say so
            self.message.content = f"**Could not load:** {exc}"
            return
        self.message.content = f"Loaded `{Path(choice).name}` in shadow: promote it to let it drive."

    def update(self) -> None:
        status = self.retraining.poll()
        running = status is not None and status.state == "running"
        if self.cancel.visible != running:
            self.cancel.visible = running
            self.progress.visible = running
        if status is not None and running and status.max_epochs:
            self.progress.value = 100.0 * status.epoch / status.max_epochs  # type: ignore[misc]
            loss = f", loss {status.loss:.4f}" if status.loss is not None else ""
            self.message.content = f"{status.message}{loss}, about {status.eta_s:.0f} s left"
        elif status is not None and status.state == "done" and not self.message.content.startswith("Done"):
            loaded = self.runtime.policy_dir == Path(status.checkpoint)
            self.message.content = result_text(status, self._previous_mse, loaded)
            self.refresh_policies()
        elif status is not None and status.state in ("failed", "cancelled"):
            self.message.content = f"**Retrain {status.state}:** {status.message}"
        want_promote = self.runtime.candidate
        if self.promote.visible != want_promote:
            self.promote.visible = want_promote
        self.refresh_sessions()


__all__ = [
    "RetrainPanel",
    "coverage_text",
    "current_test_mse",
    "result_text",
    "session_label",
    "sources_text",
]
