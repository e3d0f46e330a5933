"""``followme import`` (a ROS bag → a session) and ``followme export`` (sessions → other tools)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from app.cli.common import (
    EXIT_OK,
    BadInputError,
    add_fleet_selection,
    add_json,
    emit,
    local_session_paths,
    path_or_url,
)


def add_parsers(sub: Any) -> None:
    imp = sub.add_parser(
        "import",
        help="turn a ROS bag (ROS 1 .bag, ROS 2 sqlite3 or MCAP) into a followme session",
        description="Map a bag's range / angle topics onto the two radios, a Twist or TwistStamped "
        "topic onto the operator's command and two PoseStamped topics onto ground truth, resampled to "
        "50 Hz ticks. Without --map the topics are guessed from their types and names, and the guess is "
        "printed (save it as a map file to change it).",
    )
    imp.add_argument("bag", type=Path, metavar="BAG")
    imp.add_argument("--out", type=Path, required=True, metavar="SESSION.mcap")
    imp.add_argument("--map", type=Path, default=None, metavar="MAP.yaml", help="which topic is what")
    imp.add_argument("--name", default="", help="the session's name (default: the output's stem)")
    imp.add_argument("--overwrite", action="store_true")
    add_json(imp)
    exp = sub.add_parser(
        "export",
        help="sessions out: a LeRobot v3.0 dataset, rosbag2 directories, Foxglove-ready copies or CSV files",
        description="Write sessions for other tools: --format lerobot (a LeRobot v3.0 dataset, one "
        "episode per session: observation.state = r1, a1, r2, a2, action = v, omega, is_pair and the "
        "review CSV's columns per tick; --append adds sessions to one written before), rosbag2 (one "
        "directory per session, rosbags' Writer, MCAP storage), foxglove (a copy of each session with "
        "the 3D scene added, to open with docs/foxglove/followme-layout.json) or csv (one file per "
        "session).",
    )
    exp.add_argument(
        "sessions",
        nargs="+",
        type=path_or_url,
        metavar="SESSION.mcap",
        help="session files, s3://BUCKET/KEY.mcap objects or s3://BUCKET/PREFIX fleets (their index)",
    )
    add_fleet_selection(exp)
    exp.add_argument("--format", required=True, choices=("lerobot", "rosbag2", "foxglove", "csv"))
    exp.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="PATH",
        help="a new (or empty) folder; with --append the dataset",
    )
    exp.add_argument(
        "--inputs",
        choices=("R", "A", "RA"),
        default="RA",
        help="lerobot: the input set of is_pair (default RA)",
    )
    exp.add_argument(
        "--append",
        action="store_true",
        help="lerobot: add the sessions to the followme LeRobot dataset in --out (those already in it are "
        "skipped)",
    )
    add_json(exp)


def cmd_export(args: argparse.Namespace) -> int:
    from app.interop.export import export
    from app.interop.lerobot import LeRobotDatasetError

    args.sessions = local_session_paths(args, args.sessions)
    if not args.sessions:
        raise BadInputError(
            "no sessions: the fleet index lists none that match --chair/--since/--min-interventions"
        )
    missing = [str(s) for s in args.sessions if not s.is_file()]
    if missing:
        raise BadInputError(f"no such session file: {', '.join(missing)}")
    if args.append and args.format != "lerobot":
        raise BadInputError(f"--append adds to a LeRobot dataset; it does not go with --format {args.format}")
    try:
        report = export(args.sessions, args.format, args.out, inputs=args.inputs, append=args.append)
    except (FileExistsError, LeRobotDatasetError) as exc:
        raise BadInputError(str(exc)) from None
    unit = "messages" if args.format == "rosbag2" else "ticks"
    verb = "appended" if args.append else "exported"
    text = f"{verb} {report.sessions} sessions ({report.frames} {unit}) as {args.format} into {args.out}"
    for skipped in report.skipped:
        text += f"\n  skipped {skipped['session']}: {skipped['reason']}"
    for removed in report.removed:
        text += f"\n  removed {removed}: left by an interrupted append"
    if args.format == "lerobot":
        text += f"\n  the dataset: {report.total_episodes} episodes, {report.total_frames} frames"
    emit(args, report.as_dict(), text)
    return EXIT_OK


def cmd_import(args: argparse.Namespace) -> int:
    from app.interop.bag_import import BagImportError
    from app.interop.importer import import_bag

    if args.out.exists() and not args.overwrite:
        raise BadInputError(f"{args.out} exists; pass --overwrite to replace it")
    partial = args.out.with_name(args.out.name + ".partial")
    try:
        report = import_bag(args.bag, partial, args.map, name=args.name or args.out.stem)
    except BagImportError as exc:
        partial.unlink(missing_ok=True)
        raise BadInputError(str(exc)) from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    partial.replace(args.out)
    report.out = str(args.out)
    if report.guessed:
        print("no --map given; the topics were guessed as:\n" + report.map_yaml, file=sys.stderr)
        print("save that as a YAML file and pass --map FILE to change it", file=sys.stderr)
    offsets = ", ".join(f"{t} {o:+.3f} s" for t, o in report.header_offsets_s.items())
    text = (
        f"imported {report.ticks} ticks ({report.duration_s:.2f} s) from {args.bag} into {args.out}\n"
        + "\n".join(f"  {topic}: {count} messages" for topic, count in report.topics.items())
        + (f"\n  header stamps moved onto the bag's clock by: {offsets}" if offsets else "")
    )
    emit(args, {**report.as_dict(), "map": report.map_yaml}, text)
    return EXIT_OK


__all__ = ["add_parsers", "cmd_export", "cmd_import"]
