"""The status panel: is the loop on time, are the radios alive, who drives, is anything stopping us."""

from __future__ import annotations

import math

import viser

from app.core.runtime import LiveRuntime
from app.ui.state import LiveState
from recorder.model import TickFlag

SAFETY_FLAGS = (
    TickFlag.ESTOP,
    TickFlag.WATCHDOG,
    TickFlag.STALE_UWB,
    TickFlag.UWB_STOP,
    TickFlag.LEADER_FAR,
    TickFlag.NONFINITE_COMMAND,
    TickFlag.SPEED_LIMIT,
    TickFlag.ACCEL_LIMIT,
    TickFlag.NO_COMMAND,
    TickFlag.HOLDING,
    TickFlag.INTERVENTION,
)


def flag_names(flags: TickFlag) -> list[str]:
    return [f.name for f in SAFETY_FLAGS if flags & f and f.name is not None]


def _age(age_s: float) -> str:
    return "never" if not math.isfinite(age_s) else f"{age_s * 1e3:.0f} ms"


def status_markdown(runtime: LiveRuntime, state: LiveState) -> str:
    tick = state.tick
    if runtime.error is not None:
        error = f"{type(runtime.error).__name__}: {runtime.error}"
        return f"**The control loop stopped:** {error}. The chair was told to stop."
    if tick is None:
        return "Waiting for the first tick…"
    rates = state.radio_rates_hz()
    radios = tick.observation.radios
    applied = tick.applied
    flags = flag_names(tick.flags)
    driver = runtime.hub.driver
    rec = runtime.recording
    rows = [
        f"**Loop** {state.loop_rate_hz():.0f} Hz, late p99 {state.lateness_p99_ms():.2f} ms (last 5 s), "
        f"{runtime.scheduling}",
        *(
            f"**Radio {k}** {rates[k - 1]:.0f} Hz, last {_age(r.age_s)}"
            + ("" if r.range_valid else " — **invalid**")
            for k, r in enumerate(radios, start=1)
        ),
        f"**Mode** {tick.mode.name.lower()}"
        + (" (operator took over)" if runtime.loop.arbiter.takeover else "")
        + f"; driver: {driver.name if driver else 'nobody'}",
        f"**Applied** v {applied.v:+.2f} m/s, ω {applied.omega:+.2f} rad/s",
        "**Safety** " + (", ".join(n.lower().replace("_", " ") for n in flags) if flags else "ok"),
        "**Recording** " + (f"● {rec.elapsed_s:.0f} s, {rec.ticks} ticks" if rec.recording else "off"),
        *practice_rows(runtime),
        *hardware_rows(runtime),
    ]
    return "  \n".join(rows)


def practice_rows(runtime: LiveRuntime) -> list[str]:
    """While "practice recoveries" is on: that it is, its size, and the drift now (or why it rests)."""
    loop = runtime.loop
    practice = loop.practice
    if not practice.enabled:
        return []
    cfg = practice.config
    size = f"±{cfg.speed_std_mps:.2f} m/s, ±{cfg.yaw_rate_std_rps:.2f} rad/s"
    if loop.safety.estopped:
        now = "paused (e-stop)"
    elif not loop.mode.human_drives:
        now = f"paused ({loop.mode.name.lower()})"
    else:
        now = f"drift now v {practice.process.speed:+.2f} m/s, ω {practice.process.yaw_rate:+.2f} rad/s"
    return [f"**Practice recoveries** on ({size}): {now}"]


def hardware_rows(runtime: LiveRuntime) -> list[str]:
    """The serial devices' health: connection, frames decoded and rejected, the controller's word."""
    hardware = runtime.hardware
    if hardware is None:
        return []
    rows = []
    if hardware.uwb is not None:
        for k, radio in enumerate(hardware.uwb.radios, start=1):
            stats = radio.stats
            link = "connected" if radio.connected.is_set() else "**not connected** (retrying)"
            rows.append(
                f"**Port {k}** {radio.config.format.name} on `{radio.config.port}`: {link}; "
                f"{stats.good} frames, {stats.bad} bad, {stats.garbage_bytes} bytes skipped"
            )
    if hardware.base is not None:
        health = hardware.base.health()
        if not health["connected"]:
            rows.append(f"**Base** `{hardware.base.config.port}`: **not connected** (retrying)")
        else:
            status = health["status"] or 0
            words = [
                w for bit, w in ((1, "own timeout"), (2, "e-stop pressed"), (4, "fault")) if status & bit
            ]
            v = health["measured_v"]
            rows.append(
                f"**Base** {health['firmware'] or 'connected'}: "
                + (
                    f"v {v:+.2f} m/s measured, ack {health['ack_p50_ms']:.1f} ms"
                    if v is not None
                    else "no ack yet"
                )
                + (f"; **{', '.join(words)}**" if words else "")
                + (f"; {health['dropped']} commands not sent" if health["dropped"] else "")
            )
    return rows


class StatusPanel:
    def __init__(self, server: viser.ViserServer, runtime: LiveRuntime, state: LiveState) -> None:
        self.runtime = runtime
        self.state = state
        with server.gui.add_folder("Status"):
            self.text = server.gui.add_markdown("Waiting for the first tick…")

    def update(self) -> None:
        self.text.content = status_markdown(self.runtime, self.state)


__all__ = ["SAFETY_FLAGS", "StatusPanel", "flag_names", "hardware_rows", "practice_rows", "status_markdown"]
