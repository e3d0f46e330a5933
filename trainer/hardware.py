"""Which radios recorded a session: the device constants a simulated chair's radios were drawn from.

A policy learns its chair's radios (their range biases and angle offsets) along with the task, so a
checkpoint keeps which radios its demonstrations came from, and ``followme evaluate`` drives it on
the same ones by default (``docs/results.md``, "Radios").
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import TypeGuard


def session_hardware(metadata: Mapping[str, str]) -> dict[str, object]:
    """Which radios recorded a session, from its ``followme.session`` metadata.

    A simulated session (``source`` = ``simulator``): ``{"source": "simulator", "hardware_seed": N}``,
    the seed its radios' device constants (bias, noise level, angle offset) were drawn from: the
    ``simulator`` record's ``hardware_seed``, or the session's ``seed`` when that is null (see
    ``app.sim.world.SimConfig``); N is null when the metadata does not say. Any other session:
    ``{"source": ...}`` as its metadata says (``radios``: a real chair's, ``import``: a bag's;
    ``unknown`` without a source).
    """
    source = metadata.get("source") or "unknown"
    if source != "simulator":
        return {"source": source}
    try:
        simulator = json.loads(metadata.get("simulator") or "{}")
    except json.JSONDecodeError:
        simulator = {}
    drawn = simulator.get("hardware_seed") if isinstance(simulator, dict) else None
    seed: object = drawn if drawn is not None else metadata.get("seed")
    if isinstance(seed, str):
        try:
            seed = int(seed)
        except ValueError:
            seed = None
    return {"source": "simulator", "hardware_seed": seed if is_int(seed) else None}


def shared_hardware_seed(hardware: Sequence[Mapping[str, object]]) -> int | None:
    """The one hardware seed of simulated sessions that all share their radios; ``None`` otherwise
    (no session, sessions on different radios, real or imported radios, or radios not recorded)."""
    seeds = {h.get("hardware_seed") if h.get("source") == "simulator" else None for h in hardware}
    seed = seeds.pop() if len(seeds) == 1 else None
    return seed if is_int(seed) else None


def is_int(value: object) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool)


__all__ = ["is_int", "session_hardware", "shared_hardware_seed"]
