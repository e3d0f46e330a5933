"""What the demonstrations cover, and what they leave out, before anyone trusts the policy.

A policy imitates what it was shown and nothing else. The training MSE cannot say that a demo held no
sharp turn, no stop, or never let the leader get far ahead: the test part is cut from the same
demonstration, so it lacks the same things, and the policy scores well on it and then fails in the
field on the first corner. So :func:`coverage_report` describes the training pairs themselves, over
the pairs the model trains on (the test part is left out, like the rest of the figures):

* **range**: the mean ``(r1 + r2) / 2`` (m), as the radios measured it;
* **bearing**: where the leader was from the chair's heading (the mean of the two radios' angles,
  each turned into the chair frame: :func:`trainer.features.leader_bearing`), + left;
* **speed** and **turn rate**: the operator's ``(v, omega)``, the labels the model learns;
* **turns made in one go**: omega integrated over consecutive pairs turning the same way, the heading
  change of one sustained turn (a corner is 90°, an eight's loop 360°);
* **stops**: separate stretches of ``|v| < 0.05`` m/s lasting 0.5 s or more, and the seconds of
  demonstration (one tick period a pair), in all and per session.

Each gap is turned into a warning that names what to record. The thresholds come from the paper's
experiments, which are what the policy will be asked to drive: a figure eight of 3 m radius walked at
1 m/s, a square whose 90° corners the leader turns in place, a 30 m line, with the leader 1 to 3.4 m
from the chair. The report covers the data *as recorded*; left-right mirroring (on in the default
preset) adds each pair's mirror image to the fitted data, so a side that is missing but whose mirror
is present is only a note, not a warning, when the training mirrors.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from recorder.model import TICK_PERIOD_S
from trainer.dataset import Dataset

F64 = npt.NDArray[np.float64]

STOPPED_M_S = 0.05
"""Below this forward speed the chair is stopped: the joystick's dead zone, not a crawl."""
CRUISE_M_S = 0.6
"""From this speed on the chair is cruising (the leader walks at 1.0 m/s in the experiments)."""
WALKING_M_S = 0.8
"""The chair must have followed at least this fast: the experiments' leader walks at 1.0 m/s, and a
policy never shown walking pace extrapolates it."""
TURNING_RAD_S = 0.1
"""Above this |omega| the chair is turning: a 10 m radius at 1 m/s, beyond a straight line's wobble."""
EIGHT_RAD_S = 1.0 / 3.0
"""The turn rate a 3 m radius figure eight walked at 1 m/s takes (19°/s): the demo must reach it."""
SHARP_TURN_DEG = 30.0
"""A turn made in one go smaller than this is a curve in a path, not a turn."""
CORNER_DEG = 60.0
"""A corner: the square's leader turns 90° in place, and the demonstrator swings round after him in
one turn of about 65° (then eases into the new side over a few seconds of gentle correction)."""
SIDE_DEG = 10.0
"""The leader counts as left or right of the heading beyond this bearing (the reported shares)."""
ASIDE_DEG = 8.0
"""The leader must have been this far aside, each side: on the 3 m eight the demonstrator cuts inside
the leader's circle and keeps him within about ±10°, 5–10° off the heading for seconds each loop, so a
demo that never shows 8° for a second has not shown the policy what following round a curve looks like."""
FAR_M = 2.5
"""The leader must have been further than this: the experiments reach 3.4 m when the chair falls
behind, and a policy that never saw it does not know how to catch up."""
NEAR_M = 1.4
"""The leader must have been closer than this: it happens when the leader stops and the chair closes
in (the experiments reach 1 m); without it the policy does not know when to stop."""
STOP_S = 0.5
"""A stop lasts at least this long: shorter is a hesitation between two commands."""
EVIDENCE_S = 1.0
"""A situation counts as covered once it was demonstrated for at least this long (50 ticks): one
stray tick (a reflected range, a twitch of the stick) is no demonstration."""
MIN_SECONDS = 60.0
"""Less demonstration than this trains a policy that has seen one or two of each situation at best."""
BALANCE_SHARE = 0.8
"""Left and right turns are unbalanced when one side holds more than this share of the turning."""
BRIDGE_S = 0.3
"""Pairs at most this far apart in one session are consecutive (a dropout the dataset holds over)."""


@dataclass(frozen=True)
class CoverageReport:
    """The figures of :func:`coverage_report`; angles in degrees, omega in rad/s, None when unknown."""

    pairs: int
    seconds: float
    """Seconds of demonstration: one tick period per training pair."""
    seconds_per_session: dict[str, float]
    range_m: dict[str, float]
    """``min``, ``p5``, ``median``, ``p95``, ``max`` of ``(r1 + r2) / 2``."""
    bearing_deg: dict[str, float | None]
    """``p5``, ``p50``, ``p95`` of the leader's bearing (+ left), over the pairs with an angle."""
    bearing_left_share: float
    bearing_right_share: float
    max_bearing_left_deg: float | None
    max_bearing_right_deg: float | None
    stopped_share: float
    slow_share: float
    cruising_share: float
    reversing_share: float
    max_v_m_s: float
    turn_left_share: float
    turn_right_share: float
    max_omega_left_rad_s: float
    max_omega_right_rad_s: float
    largest_turn_left_deg: float
    largest_turn_right_deg: float
    stops: int
    mirrored: bool
    """Whether the training mirrors the pairs left-right (then a missing side is a note)."""
    warnings: list[str]
    notes: list[str]

    def summary(self) -> str:
        """One line: the seconds, ranges, turns and stops (the Retrain panel's)."""
        return (
            f"{self.seconds:.0f} s of demonstrations, leader {self.range_m['min']:.1f}–"
            f"{self.range_m['max']:.1f} m away, turns in one go up to {self.largest_turn_left_deg:.0f}° "
            f"left / {self.largest_turn_right_deg:.0f}° right, {self.stops} stop{'s' * (self.stops != 1)}"
        )

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: every figure, the warnings, the notes and :meth:`summary`."""
        return {**asdict(self), "summary": self.summary()}

    def describe(self) -> str:
        """The report as text, one line a figure, then the warnings and the notes."""
        r, b = self.range_m, self.bearing_deg

        def deg(x: float | None) -> str:
            return "–" if x is None else f"{x:.0f}°"

        def pct(x: float) -> str:
            return f"{100 * x:.0f} %"

        sessions = ", ".join(f"{k} {v:.0f} s" for k, v in self.seconds_per_session.items())
        lines = [
            f"what the demonstrations cover ({self.pairs:,} training pairs, {self.seconds:.0f} s"
            + ("; mirrored left-right for training):" if self.mirrored else "):"),
            f"  sessions  {sessions}",
            f"  range     min {r['min']:.2f}  p5 {r['p5']:.2f}  median {r['median']:.2f}  "
            f"p95 {r['p95']:.2f}  max {r['max']:.2f} m",
            f"  bearing   p5 {deg(b['p5'])}  median {deg(b['p50'])}  p95 {deg(b['p95'])}; leader left "
            f"(> {SIDE_DEG:.0f}°) {pct(self.bearing_left_share)}, right {pct(self.bearing_right_share)}; "
            f"widest {deg(self.max_bearing_left_deg)} left, {deg(self.max_bearing_right_deg)} right",
            f"  speed     stopped {pct(self.stopped_share)}, slow {pct(self.slow_share)}, cruising "
            f"(≥ {CRUISE_M_S} m/s) {pct(self.cruising_share)}, reversing {pct(self.reversing_share)}; "
            f"max {self.max_v_m_s:.2f} m/s",
            f"  turning   left {pct(self.turn_left_share)}, right {pct(self.turn_right_share)} "
            f"(|ω| > {TURNING_RAD_S} rad/s); fastest {self.max_omega_left_rad_s:.2f} rad/s left, "
            f"{self.max_omega_right_rad_s:.2f} rad/s right",
            f"  turns     largest in one go {self.largest_turn_left_deg:.0f}° left, "
            f"{self.largest_turn_right_deg:.0f}° right",
            f"  stops     {self.stops} (|v| < {STOPPED_M_S} m/s for {STOP_S} s or more)",
        ]
        lines += [f"  warning: {w}" for w in self.warnings] or ["  no warnings"]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def pair_columns(dataset: Dataset, idx: npt.ArrayLike) -> tuple[F64, F64]:
    """``(distance, bearing)`` of the pairs ``idx``: the raw readings of each pair's own tick."""
    ix = np.asarray(idx, dtype=np.int64)
    distance, bearing = np.empty(len(ix)), np.empty(len(ix))
    for s in np.unique(dataset.session[ix]):
        sel = dataset.session[ix] == s
        data = dataset.sessions[int(s)]
        at = np.searchsorted(data.rows, dataset.row[ix[sel]])
        distance[sel], bearing[sel] = data.distance[at], data.bearing[at]
    return distance, bearing


def coverage_report(dataset: Dataset, idx: npt.ArrayLike | None = None, *, mirrored: bool) -> CoverageReport:
    """Describe the pairs ``idx`` of ``dataset`` (all by default): pass the training pairs.

    ``mirrored``: whether the training mirrors them (``TrainResult.mirrored``), which decides whether
    a missing side is a warning or a note.
    """
    ix = np.arange(len(dataset)) if idx is None else np.asarray(idx, dtype=np.int64)
    if not len(ix):
        raise ValueError("no pairs to describe")
    ix = ix[np.lexsort((dataset.t[ix], dataset.session[ix]))]
    distance, bearing = pair_columns(dataset, ix)
    v = dataset.target[ix, 0].astype(np.float64)
    omega = dataset.target[ix, 1].astype(np.float64)
    session, t = dataset.session[ix], dataset.t[ix]
    step = np.diff(t)
    linked = (session[1:] == session[:-1]) & (step > 0) & (step <= BRIDGE_S + 1e-9)
    dt = np.full(len(ix), TICK_PERIOD_S)  # a bridged dropout is held at the pair's command
    dt[:-1][linked] = step[linked]
    per_session: dict[str, float] = {}
    for s in np.unique(session):
        name = dataset.sessions[int(s)].name
        per_session[name] = per_session.get(name, 0.0) + float((session == s).sum() * TICK_PERIOD_S)

    degrees = np.degrees(bearing[np.isfinite(bearing)])
    stopped = np.abs(v) < STOPPED_M_S
    turns = [_runs(sign * omega > TURNING_RAD_S, sign * omega * dt, linked) for sign in (1.0, -1.0)]
    report = CoverageReport(
        pairs=len(ix),
        seconds=len(ix) * TICK_PERIOD_S,
        seconds_per_session=per_session,
        range_m=dict(
            zip(("min", "p5", "median", "p95", "max"), _pct(distance, 0, 5, 50, 95, 100), strict=True)
        ),
        bearing_deg=dict(
            zip(("p5", "p50", "p95"), _pct(degrees, 5, 50, 95) if len(degrees) else [None] * 3, strict=True)
        ),
        bearing_left_share=_share(degrees > SIDE_DEG, len(degrees)),
        bearing_right_share=_share(degrees < -SIDE_DEG, len(degrees)),
        max_bearing_left_deg=float(degrees.max()) if len(degrees) else None,
        max_bearing_right_deg=float(-degrees.min()) if len(degrees) else None,
        stopped_share=_share(stopped, len(ix)),
        slow_share=_share((v >= STOPPED_M_S) & (v < CRUISE_M_S), len(ix)),
        cruising_share=_share(v >= CRUISE_M_S, len(ix)),
        reversing_share=_share(v <= -STOPPED_M_S, len(ix)),
        max_v_m_s=float(v.max()),
        turn_left_share=_share(omega > TURNING_RAD_S, len(ix)),
        turn_right_share=_share(omega < -TURNING_RAD_S, len(ix)),
        max_omega_left_rad_s=max(float(omega.max()), 0.0),
        max_omega_right_rad_s=max(float(-omega.min()), 0.0),
        largest_turn_left_deg=math.degrees(turns[0].max(initial=0.0)),
        largest_turn_right_deg=math.degrees(turns[1].max(initial=0.0)),
        stops=int((_runs(stopped, dt, linked) >= STOP_S - 1e-9).sum()),
        mirrored=mirrored,
        warnings=[],
        notes=[],
    )
    evidence = {
        "far": float(dt[distance > FAR_M].sum()),
        "near": float(dt[distance < NEAR_M].sum()),
        "walking": float(dt[v >= WALKING_M_S].sum()),
        "rate_left": float(dt[omega >= EIGHT_RAD_S].sum()),
        "rate_right": float(dt[omega <= -EIGHT_RAD_S].sum()),
        "aside_left": float(dt[np.nan_to_num(bearing) >= math.radians(ASIDE_DEG)].sum()),
        "aside_right": float(dt[np.nan_to_num(bearing) <= -math.radians(ASIDE_DEG)].sum()),
        "angles": float(np.isfinite(bearing).sum() * TICK_PERIOD_S),
    }
    _judge(report, {k: round(x, 9) for k, x in evidence.items()})  # 50 × 0.02 s is a second
    return report


def _judge(c: CoverageReport, evidence: dict[str, float]) -> None:
    """Fill ``c.warnings`` and ``c.notes``: each gap, with what to record to close it."""
    warn, note = c.warnings.append, c.notes.append
    if c.seconds < MIN_SECONDS:
        warn(f"less than {MIN_SECONDS:.0f} s of demonstrations ({c.seconds:.0f} s): record more")
    if c.stops == 0:
        warn("no stops: record the leader stopping and starting")
    if evidence["far"] < EVIDENCE_S:
        warn(f"the leader was never further than {FAR_M} m: record some catching up")
    if evidence["near"] < EVIDENCE_S:
        warn(f"the leader was never closer than {NEAR_M} m: record the leader stopping close")
    if evidence["walking"] < EVIDENCE_S:
        warn(f"the chair never followed at {WALKING_M_S} m/s or more: record following at walking pace")

    def sided(
        ok: tuple[bool, bool], missing: str, record: str, ask: tuple[bool, bool] = (True, True)
    ) -> None:
        """Per side (left, right) not ``ok``: a warning, or a note when mirroring fills it from the
        other side. A side not ``ask``-ed is left to an earlier, plainer finding."""
        for k, side in enumerate(("left", "right")):
            if ok[k] or not ask[k]:
                continue
            text, other = missing.format(side=side), ("right", "left")[k]
            if c.mirrored and ok[1 - k]:
                note(f"{text}; mirroring fills it in from the {other}")
            else:
                warn(f"{text}: {record}")

    sided(
        (evidence["rate_left"] >= EVIDENCE_S, evidence["rate_right"] >= EVIDENCE_S),
        f"the chair never turned {{side}} at {math.degrees(EIGHT_RAD_S):.0f}°/s for a second "
        "(a 3 m figure eight at 1 m/s)",
        "record tighter curves",
    )
    turns = (c.largest_turn_left_deg, c.largest_turn_right_deg)
    sharp = (turns[0] >= SHARP_TURN_DEG, turns[1] >= SHARP_TURN_DEG)
    sided(sharp, f"no turns sharper than {SHARP_TURN_DEG:.0f}° to the {{side}}", "record some")
    sided(
        (turns[0] >= CORNER_DEG, turns[1] >= CORNER_DEG),
        f"no turn of {CORNER_DEG:.0f}° or more to the {{side}} in one go",
        "record the leader turning corners",
        ask=sharp,
    )
    if evidence["angles"] >= EVIDENCE_S:
        sided(
            (evidence["aside_left"] >= EVIDENCE_S, evidence["aside_right"] >= EVIDENCE_S),
            f"the leader was never {ASIDE_DEG:.0f}° or more to the {{side}} of the heading for a second",
            "record the leader walking curves and stepping aside",
        )
    else:
        note("no angles of arrival recorded: the leader's bearing is unknown")
    turning = c.turn_left_share + c.turn_right_share
    if turning * c.seconds >= EVIDENCE_S:
        share = c.turn_left_share / turning
        if max(share, 1 - share) > BALANCE_SHARE:
            side, other = ("left", "right") if share > 0.5 else ("right", "left")
            text = f"left and right turns are unbalanced ({100 * max(share, 1 - share):.0f} % {side})"
            if c.mirrored:
                note(f"{text}; mirroring balances them")
            else:
                warn(f"{text}: record turns to the {other}")


def _runs(flag: npt.NDArray[np.bool_], amount: F64, linked: npt.NDArray[np.bool_]) -> F64:
    """The sum of ``amount`` over each run of consecutive flagged pairs (one value a run).

    A turn made in one go is a run of pairs turning the same way faster than :data:`TURNING_RAD_S`
    (its heading change: the sum of ``omega · dt``); a stop is a run of stopped pairs (its length: the
    sum of ``dt``). A pair is consecutive with the next when ``linked`` (same session, a bridged gap).
    """
    starts = flag & ~np.concatenate([[False], flag[:-1] & linked])
    run = np.cumsum(starts) - 1
    if not flag.any():
        return np.zeros(0)
    return np.bincount(run[flag], weights=amount[flag]).astype(np.float64)


def _pct(x: F64, *q: float) -> list[float]:
    return [float(p) for p in np.percentile(x, q)]


def _share(mask: npt.NDArray[np.bool_], n: int) -> float:
    return float(np.count_nonzero(mask) / n) if n else 0.0


__all__ = ["CoverageReport", "coverage_report", "pair_columns"]
