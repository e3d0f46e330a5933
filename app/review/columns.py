"""The per-tick columns of a session as a table: one definition for every table followme writes.

The review's CSV (:func:`app.review.export.ticks_csv`) and the LeRobot export
(:mod:`app.interop.lerobot`) carry the same columns under the same names, and both take them from
:data:`TICK_COLUMNS`: the name, the unit, the stored type, the MCAP topic and field the value comes
from, and how it is computed from :class:`~recorder.arrays.SessionArrays` and the review labels. A
column added here appears in both; ``docs/session-format.md`` has the same table, and a test checks
it against this one so the documentation cannot drift.

Values are numbers per tick, NaN where the tick lacks the quantity (no operator command, no ground
truth, a radio that never reported): the CSV writes an empty cell there, LeRobot stores the NaN. Two
columns are codes: ``mode`` (:class:`~recorder.model.Mode`; the CSV writes its name, LeRobot its
integer with the names in the feature's info) and ``flags`` (the :class:`~recorder.model.TickFlag`
bit set; the CSV writes the names joined by ``|``, LeRobot the integer).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from recorder.arrays import SessionArrays
from recorder.labels import SessionLabels
from recorder.model import Mode, TickFlag

Values = npt.NDArray[np.generic]
Compute = Callable[[SessionArrays, SessionLabels], Values]

MODE_CODES: Mapping[int, str] = {m.value: m.name.lower() for m in Mode}
"""``mode``'s integer codes and their names."""
FLAG_BITS: Mapping[int, str] = {f.value: f.name for f in TickFlag if f.value and f.name}
"""``flags``' bits and their names."""


@dataclass(frozen=True)
class TickColumn:
    """One per-tick column: what it is called, holds and comes from.

    ``dtype`` is the stored type (LeRobot's feature dtype: ``float32``, ``float64``, ``int64`` or
    ``bool``); ``digits`` the decimals the CSV prints (``None``: an integer or a flag); ``codes`` /
    ``bits`` name the values of a code column (``mode``) or a bit set (``flags``).
    """

    name: str
    unit: str
    dtype: str
    topic: str
    field: str
    meaning: str
    compute: Compute = dataclasses.field(repr=False, compare=False)
    digits: int | None = None
    codes: Mapping[int, str] | None = None
    bits: Mapping[int, str] | None = None

    def values(self, arrays: SessionArrays, labels: SessionLabels) -> Values:
        """The column over the session's ticks in its stored type; NaN (floats) where it is absent."""
        raw = np.asarray(self.compute(arrays, labels))
        if self.dtype.startswith("float"):
            out = raw.astype(self.dtype)
            return np.where(np.isfinite(out), out, np.nan).astype(self.dtype)  # inf (never reported): absent
        return raw.astype(self.dtype)


def _where(valid: npt.NDArray[np.bool_], values: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return np.where(valid, values, np.nan)


def _radio(k: int) -> tuple[TickColumn, ...]:
    topic, n = f"/uwb/{k + 1}", k + 1
    return (
        TickColumn(f"r{n}_m", "m", "float32", topic, "range", f"radio {n}'s range to the leader's tag",
                   lambda a, _: a.ranges[:, k], 4),
        TickColumn(f"a{n}_deg", "deg", "float32", topic, "aoa",
                   f"radio {n}'s angle of arrival (its own frame)", lambda a, _: np.degrees(a.aoas[:, k]), 3),
        TickColumn(f"r{n}_valid", "", "bool", topic, "range_valid", f"radio {n}'s range is a real reading",
                   lambda a, _: a.range_valid[:, k]),
        TickColumn(f"a{n}_valid", "", "bool", topic, "aoa_valid", f"radio {n}'s angle is a real reading",
                   lambda a, _: a.aoa_valid[:, k]),
        TickColumn(f"age{n}_s", "s", "float32", topic, "age",
                   f"age of radio {n}'s reading (absent: never reported)", lambda a, _: a.uwb_age[:, k], 4),
    )  # fmt: skip


def _twist(prefix: str, topic: str, who: str, valid: Callable[[SessionArrays], npt.NDArray[np.bool_]],
           values: Callable[[SessionArrays], npt.NDArray[np.float64]]) -> tuple[TickColumn, ...]:  # fmt: skip
    return (
        TickColumn(f"{prefix}_v", "m/s", "float32", topic, "twist.linear.x", f"{who}: forward speed",
                   lambda a, _: _where(valid(a), values(a)[:, 0]), 4),
        TickColumn(f"{prefix}_omega", "rad/s", "float32", topic, "twist.angular.z", f"{who}: yaw rate",
                   lambda a, _: _where(valid(a), values(a)[:, 1]), 4),
    )  # fmt: skip


def _pose(prefix: str, topic: str, who: str, yaw: bool) -> tuple[TickColumn, ...]:
    def pose(a: SessionArrays) -> npt.NDArray[np.float64]:
        return a.leader_pose if prefix == "leader" else a.chair_pose

    columns = (
        TickColumn(f"{prefix}_x", "m", "float32", topic, "pose.position.x",
                   f"ground truth: the {who}'s x", lambda a, _: _where(a.truth_valid, pose(a)[:, 0]), 4),
        TickColumn(f"{prefix}_y", "m", "float32", topic, "pose.position.y",
                   f"ground truth: the {who}'s y", lambda a, _: _where(a.truth_valid, pose(a)[:, 1]), 4),
    )  # fmt: skip
    if not yaw:
        return columns
    return (
        *columns,
        TickColumn(f"{prefix}_yaw_deg", "deg", "float32", topic, "pose.orientation (yaw)",
                   f"ground truth: the {who}'s heading (world)",
                   lambda a, _: np.degrees(_where(a.truth_valid, pose(a)[:, 2])), 3),
    )  # fmt: skip


TICK = "/followme/tick"
TICK_COLUMNS: tuple[TickColumn, ...] = (
    TickColumn("t_s", "s", "float64", TICK, "header.stamp", "seconds since the session's first tick",
               lambda a, _: a.t, 3),
    TickColumn("stamp_ns", "ns", "int64", TICK, "header.stamp", "the tick's wall-clock time (Unix epoch)",
               lambda a, _: a.stamp_ns),
    TickColumn("tick_index", "", "int64", TICK, "index",
               "the tick counter since the session started (gaps: skipped ticks)", lambda a, _: a.index),
    TickColumn("mode", "", "int64", TICK, "mode",
               "who drives: " + ", ".join(f"{k} {v}" for k, v in MODE_CODES.items()),
               lambda a, _: a.mode, codes=MODE_CODES),
    TickColumn("flags", "", "int64", TICK, "flags", "the safety layer's TickFlag bit set",
               lambda a, _: a.flags, bits=FLAG_BITS),
    TickColumn("intervention", "", "bool", TICK, "intervention", "the operator took over on this tick",
               lambda a, _: a.intervention),
    TickColumn("excluded", "", "bool", "NAME.labels.json", "segments (kind exclude)",
               "inside a review label that excludes it from training",
               lambda a, labels: labels.excluded_mask(a.stamp_ns)),
    *_radio(0),
    *_radio(1),
    *_twist("human", "/cmd_vel/human", "the operator's command", lambda a: a.human_valid, lambda a: a.human),
    TickColumn("human_age_s", "s", "float32", TICK, "human_age", "age of the operator's command",
               lambda a, _: a.human_age, 4),
    *_twist("policy", "/cmd_vel/controller", "what the policy or baseline asked for",
            lambda a: a.controller_valid, lambda a: a.controller),
    *_twist("applied", "/cmd_vel/applied", "what the safety layer let through",
            lambda a: np.ones(len(a), dtype=bool), lambda a: a.applied),
    *_pose("leader", "/ground_truth/leader", "leader", yaw=False),
    *_pose("chair", "/ground_truth/chair", "chair", yaw=True),
    TickColumn("lateness_ms", "ms", "float32", TICK, "lateness",
               "how late the tick started against its schedule", lambda a, _: a.lateness * 1e3, 3),
)  # fmt: skip
"""Every per-tick column, in the CSV's order."""

COLUMN_NAMES: tuple[str, ...] = tuple(c.name for c in TICK_COLUMNS)


def tick_table(arrays: SessionArrays, labels: SessionLabels) -> dict[str, Values]:
    """Every column of :data:`TICK_COLUMNS` over the session's ticks, by name."""
    return {column.name: column.values(arrays, labels) for column in TICK_COLUMNS}


__all__ = ["COLUMN_NAMES", "FLAG_BITS", "MODE_CODES", "TICK_COLUMNS", "TickColumn", "tick_table"]
