"""Qorvo QM33 / DWM3000-family SDK output: ranging results as text, in either of two dialects.

- The CLI firmware's FiRa notifications (DW3_QM33_SDK 1.x), one per ranging round, the measurements
  on the same or the following lines::

      SESSION_INFO_NTF: {session_handle=1, sequence_number=39, block_index=39, n_measurements=1
       [mac_address=0x0001, status="SUCCESS", distance[cm]=71, loc_az_pdoa=65.35, loc_az=24.90, ...]}

  ``distance[cm]`` is the range, ``loc_az`` the local azimuth (degrees); a measurement whose status
  is not ``SUCCESS`` (``RX_TIMEOUT``...) carries no range and is skipped (counted).
- Older SDK builds' compact JSON, one line per round, optionally behind a ``JSxxxx`` length prefix::

      {"Block":12,"results":[{"Addr":"0x0001","Status":"Ok","D_cm":166,"LAoA_deg":-9.65,...}]}

:class:`QorvoParser` reads both from one stream. The angle's sign is the radio's (see
``docs/hardware.md`` for flipping it in the config when a radio is mounted upside down).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence

from app.devices.lines import LineBuffer
from app.devices.measurement import ParserStats, RadioMeasurement

BAUD = 115200
NTF_START = "SESSION_INFO_NTF:"
MAX_RANGE_M = 500.0
_MEASUREMENT_START = "[mac_address="
MAX_NOTIFICATION = 2048
"""Characters of one notification (a round of 8 peers is ~1,000): a longer one is noise."""
_JS_PREFIX = re.compile(r"^JS[0-9A-Fa-f]{4}")


def session_info_line(sequence: int, results: Sequence[tuple[str, float | None, float | None]]) -> str:
    """One notification as the CLI firmware prints it: ``(mac, distance m or None, azimuth °)`` each."""
    parts = []
    for mac, distance, azimuth in results:
        if distance is None:
            parts.append(f'[mac_address={mac}, status="RX_TIMEOUT"]')
            continue
        fields = f'mac_address={mac}, status="SUCCESS", distance[cm]={round(distance * 100)}'
        if azimuth is not None:
            fields += f", loc_az_pdoa={azimuth * 0.9:.2f}, loc_az={azimuth:.2f}, loc_az_fom=100"
        parts.append(f"[{fields}]")
    head = f"{NTF_START} {{session_handle=1, sequence_number={sequence}, block_index={sequence}, "
    return head + f"n_measurements={len(results)}\n " + ";\n ".join(parts) + "}"


def json_line(block: int, results: Sequence[tuple[str, float | None, float | None]]) -> str:
    """One round in the older compact JSON."""
    items: list[dict[str, object]] = []
    for mac, distance, azimuth in results:
        if distance is None:
            items.append({"Addr": mac, "Status": "Err"})
        else:
            items.append(
                {
                    "Addr": mac,
                    "Status": "Ok",
                    "D_cm": round(distance * 100),
                    "LAoA_deg": round(azimuth or 0.0, 2),
                }
            )
    return json.dumps({"Block": block, "results": items}, separators=(",", ":"))


class QorvoParser:
    """Streaming decoder for both dialects; ``feed(bytes, received_ns)`` returns new measurements."""

    def __init__(self) -> None:
        self.stats = ParserStats()
        self._lines = LineBuffer(self.stats)
        self._notification: list[str] | None = None

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the end of a line."""
        return self._lines.buffered

    def feed(self, data: bytes, received_ns: int) -> list[RadioMeasurement]:
        out: list[RadioMeasurement] = []
        for line in self._lines.feed(data):
            out += self._line(line.strip(), received_ns)
        return out

    def _line(self, line: str, received_ns: int) -> list[RadioMeasurement]:
        if self._notification is not None and (NTF_START in line or not line.startswith("[")):
            self.stats.reject("notification_cut_off")  # something else began before its "}"
            self._notification = None
        if NTF_START in line:
            self._notification = [line[line.index(NTF_START) :]]
        elif self._notification is not None:
            self._notification.append(line)
        else:
            body = _JS_PREFIX.sub("", line)
            if body.startswith("{"):
                return self._json(body, received_ns)
            if line:
                self.stats.garbage_bytes += len(line) + 1  # prompts, echoes, boot messages
            return []
        text = " ".join(self._notification)
        if "}" not in text:
            if len(self._notification) > 64 or len(text) > MAX_NOTIFICATION:
                self.stats.reject("notification_too_long")
                self._notification = None
            return []
        self._notification = None
        return self._session_info(text[: text.index("}") + 1], received_ns)

    def _session_info(self, text: str, received_ns: int) -> list[RadioMeasurement]:
        if not text.startswith(NTF_START + " {") or "n_measurements=" not in text:
            self.stats.reject("malformed_notification")
            return []
        out = []
        for body in _measurement_bodies(text):
            fields = _fields(body)
            status = fields.get("status")
            if status is None:
                self.stats.reject("no_status")
                continue
            if status != "SUCCESS":  # the radio says this round measured nothing (RX_TIMEOUT...)
                self.stats.missed += 1
                continue
            measurement = _measurement(fields.get("distance[cm]"), fields.get("loc_az"), fields, received_ns)
            if measurement is None:
                self.stats.reject("bad_value")
                continue
            out.append(measurement)
        self.stats.good += 1
        return out

    def _json(self, body: str, received_ns: int) -> list[RadioMeasurement]:
        try:
            data = json.loads(body)
            results = data["results"]
            if not isinstance(results, list):
                raise TypeError("results is not a list")
        except (ValueError, KeyError, TypeError, RecursionError):  # deep nesting is noise too
            self.stats.reject("malformed_json")
            return []
        out = []
        for item in results:
            if not isinstance(item, dict) or "Status" not in item:
                self.stats.reject("no_status")
                continue
            if str(item["Status"]).lower() != "ok":
                self.stats.missed += 1
                continue
            measurement = _measurement(
                item.get("D_cm"),
                item.get("LAoA_deg"),
                {"mac_address": str(item.get("Addr", ""))},
                received_ns,
            )
            if measurement is None:
                self.stats.reject("bad_value")
                continue
            out.append(measurement)
        self.stats.good += 1
        return out


def _fields(body: str) -> dict[str, str]:
    """``key=value, key="text", ...`` → a dict (split, not a regex: linear whatever the input)."""
    fields = {}
    for part in body.split(","):
        key, sign, value = part.partition("=")
        if sign:
            fields[key.strip()] = value.strip().strip('"')
    return fields


def _measurement_bodies(text: str) -> list[str]:
    """Each ``[mac_address=..., ...]`` of a notification, without its brackets (field names such as
    ``distance[cm]`` carry brackets of their own, so this is a split, not a bracket match)."""
    starts = [m.start() for m in re.finditer(re.escape(_MEASUREMENT_START), text)]
    bodies = []
    for k, start in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else len(text)
        bodies.append(text[start + 1 : end].rstrip().rstrip("}").rstrip().rstrip(";").rstrip().rstrip("]"))
    return bodies


def _measurement(
    distance_cm: object, azimuth_deg: object, fields: dict[str, str], received_ns: int
) -> RadioMeasurement | None:
    try:
        distance = float(distance_cm) / 100.0  # type: ignore[arg-type]
        azimuth = math.nan if azimuth_deg is None else math.radians(float(azimuth_deg))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    if not (0.0 <= distance <= MAX_RANGE_M) or not (math.isnan(azimuth) or abs(azimuth) <= math.pi):
        return None
    return RadioMeasurement(distance, azimuth, received_ns, tag=fields.get("mac_address", ""))


__all__ = ["BAUD", "QorvoParser", "json_line", "session_info_line"]
