"""``followme sync``: a chair's sessions, labels and policies into the fleet's object store."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from app.cli.common import EXIT_OK, BadInputError, add_json, emit, positive_int


def add_parsers(sub: Any) -> None:
    sy = sub.add_parser(
        "sync",
        help="upload sessions, their labels and the policies to s3://BUCKET/PREFIX (idempotent)",
        description="Upload the sessions of SESSIONS_DIR (recovered copies of truncated ones; never one "
        "being recorded), their review labels and the policies registry to S3-compatible storage, and "
        "update the fleet index there. Unchanged files are not sent again. Credentials come from the "
        "standard AWS environment and files; the endpoint too (AWS_ENDPOINT_URL), or --endpoint.",
    )
    sy.add_argument("sessions", type=Path, metavar="SESSIONS_DIR")
    sy.add_argument("destination", metavar="s3://BUCKET/PREFIX")
    sy.add_argument(
        "--endpoint", default=None, metavar="URL", help="the S3 server (default: AWS's, or AWS_ENDPOINT_URL)"
    )
    sy.add_argument(
        "--policies",
        type=Path,
        default=None,
        metavar="DIR",
        help="the policies registry to sync too (default: a 'policies' folder beside SESSIONS_DIR, if any)",
    )
    sy.add_argument(
        "--index-every",
        type=positive_int,
        default=None,
        metavar="N",
        help="sessions sent between two updates of the fleet index (default 100)",
    )
    sy.add_argument(
        "--delete",
        action="store_true",
        help="remove from the store the sessions this folder synced before and no longer holds",
    )
    add_json(sy)


def cmd_sync(args: argparse.Namespace) -> int:
    from app.fleet.objectstore import S3Location, s3_client
    from app.fleet.sync import FleetSync

    try:
        location = S3Location.parse(args.destination)
    except ValueError as exc:
        raise BadInputError(str(exc)) from None
    if not args.sessions.is_dir():
        raise BadInputError(f"{args.sessions}: no such sessions folder")
    policies = args.policies
    if policies is None and (args.sessions.parent / "policies").is_dir():
        policies = args.sessions.parent / "policies"
    if policies is not None and not policies.is_dir():
        raise BadInputError(f"--policies {policies}: no such folder")

    def say(text: str) -> None:
        print(f"  {text}", file=sys.stderr, flush=True)

    client = s3_client(args.endpoint)  # an ObjectStoreError below is exit 1, with its reason
    report = FleetSync(
        client, location, args.sessions, policies=policies, delete=args.delete, progress=say
    ).run()
    text = (
        f"synced {args.sessions} to {location.url()} in {report.seconds:.1f} s: {len(report.uploaded)} sent "
        f"({report.bytes_sent / 1e6:.1f} MB), {report.unchanged} unchanged, {len(report.indexed_only)} "
        f"indexed only, {len(report.labels)} labels, {report.policies} policy files; "
        f"the index lists {report.index_entries} sessions"
    )
    for path in report.recovered:
        text += f"\n  {path}: truncated, sent as its recovered copy"
    for path in report.recording:
        text += f"\n  {path}: being recorded, left for the next sync"
    for skipped in report.skipped:
        text += f"\n  {skipped['session']}: skipped: {skipped['reason']}"
    for key in report.deleted:
        text += f"\n  deleted {key}"
    emit(args, report.as_dict(), text)
    return EXIT_OK
