"""Shadow panel: how the policy would have driven, beside the operator who drives (live figures).

The figures are the core's :class:`~app.evaluation.shadow.ShadowTracker` (since the policy was
loaded; the same code as ``followme shadow`` offline). Human against policy ``(v, ω)`` is on the
commands plot; the policy's intended path is drawn in the scene.
"""

from __future__ import annotations

import math

import viser

from app.ui.core_client import CoreClient


def _f(value: float, fmt: str) -> str:
    return "–" if not math.isfinite(value) else format(value, fmt)


def shadow_markdown(runtime: CoreClient) -> str:
    m = runtime.shadow_metrics()
    if not runtime.has_policy or m is None:
        return "_Load a policy and choose **shadow**: it predicts beside you while you drive._"
    if m.compared == 0:
        return "_Policy loaded. In **shadow** mode its predictions are compared with your driving here._"
    return "  \n".join(
        [
            f"**Compared** {m.compared} ticks ({m.compared / 50:.0f} s)",
            f"**MAE** v {_f(m.mae_v, '.3f')} m/s, ω {_f(m.mae_omega, '.3f')} rad/s",
            f"**Agreement** {_f(m.agreement * 100, '.0f')} % (within {m.config.v_tolerance} m/s "
            f"and {m.config.omega_tolerance} rad/s)",
            f"**Would have intervened** {m.would_intervene}×",
            f"**Policy step** p50 {_f(m.step_p50_us, '.0f')} µs, p99 {_f(m.step_p99_us, '.0f')} µs",
        ]
    )


class ShadowPanel:
    def __init__(self, server: viser.ViserServer, runtime: CoreClient) -> None:
        self.runtime = runtime
        with server.gui.add_folder("Shadow"):
            self.text = server.gui.add_markdown(shadow_markdown(runtime))

    def update(self) -> None:
        text = shadow_markdown(self.runtime)
        if self.text.content != text:
            self.text.content = text


__all__ = ["ShadowPanel", "shadow_markdown"]
