"""``followme review`` (the session review UI, or ``--list`` the library) and ``followme compare``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from app.cli.common import (
    EXIT_OK,
    BadInputError,
    add_fleet_selection,
    add_json,
    add_serve_arguments,
    emit,
    path_or_url,
    positive_float,
    serve_until_stopped,
)


def add_parsers(sub: Any) -> None:
    review = sub.add_parser(
        "review",
        help="review sessions in the browser: library, replay, plots, labels, downloads, compare",
        description="Serve the session review UI over a folder of sessions (or the files given). "
        "With --list, print the library and exit. Ctrl-C stops.",
    )
    review.add_argument(
        "sources",
        nargs="+",
        type=path_or_url,
        metavar="DIR_OR_FILE",
        help="folders, session files, or s3://BUCKET/PREFIX fleets (listed from their index alone)",
    )
    add_fleet_selection(review)
    add_serve_arguments(review, default_port=8090)
    review.add_argument(
        "--list", action="store_true", help="print the library (sessions and bad files) and exit"
    )
    review.add_argument("--open", default=None, metavar="FILE", help="open this session at start")
    review.add_argument(
        "--duration", type=positive_float, default=None, metavar="SECONDS", help="stop after this long"
    )
    add_json(review)
    compare = sub.add_parser(
        "compare",
        help="two sessions' closed-loop metrics side by side",
        description="Closed-loop metrics of session A and session B (the figures of followme evaluate), "
        "the better one in bold where lower or higher is clearly better.",
    )
    compare.add_argument("a", type=Path, metavar="A.mcap")
    compare.add_argument("b", type=Path, metavar="B.mcap")
    add_json(compare)


def _check_sources(sources: list[Path | str]) -> None:
    missing = [str(s) for s in sources if isinstance(s, Path) and not s.exists()]
    if missing:
        raise BadInputError(f"no such file or folder: {', '.join(missing)}")


def _library_text(entries: list[Any]) -> str:
    from app.review.library import duration_text, modes_text, notable

    lines = []
    for e in entries:
        if e.ok:
            lines.append(
                f"{e.name:<28} {(e.start or '')[:19]:<20} {duration_text(e.duration_s):>8} "
                f"{modes_text(e):<24} {notable(e)}".rstrip()
            )
        else:
            lines.append(f"{Path(e.path).name:<28} {e.status.upper()}: {e.reason}")
    return "\n".join(lines) or "no .mcap files"


def cmd_review(args: argparse.Namespace) -> int:
    _check_sources(args.sources)
    from app.fleet.index import IndexFilter

    selection = IndexFilter(tuple(args.chair), args.since, args.min_interventions)
    if args.list:
        from app.review.library import scan_library

        entries = scan_library(args.sources, selection)
        emit(args, {"entries": [e.as_dict() for e in entries]}, _library_text(entries))
        return EXIT_OK
    from app.ui.review.server import ReviewUI
    from app.ui.server import UiConfig

    ui = ReviewUI(
        args.sources, UiConfig(host=args.host, port=args.port, token=args.token), selection=selection
    )
    try:
        ui.start()
    except OSError as exc:
        ui.close()
        raise BadInputError(f"cannot serve on {args.host}:{args.port}: {exc.strerror or exc}") from None
    if args.open is not None:
        problem = ui.open(str(args.open))
        if problem:
            ui.close()
            raise BadInputError(problem)
    from app.ui.addresses import served_addresses

    urls = [a.ui for a in served_addresses(args.host, ui.gateway.port, ui.token)]
    if args.json:
        entries = ui.library.entries
        listed = {"sessions": sum(e.ok for e in entries), "other_files": sum(not e.ok for e in entries)}
        sys.stdout.write(json.dumps({"url": ui.url, "urls": urls, **listed}) + "\n")
    else:
        for url in urls:  # off loopback: every LAN address with the token, as followme demo prints them
            print(f"followme review: {url}", flush=True)
    sys.stdout.flush()
    try:
        serve_until_stopped(args.duration)
    finally:
        ui.close()
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from app.evaluation.metrics import run_metrics
    from app.review.compare import compare_markdown, compare_metrics
    from recorder.reader import read_session

    a, b = read_session(args.a), read_session(args.b)
    ma, mb = run_metrics(a), run_metrics(b)
    payload = {
        "a": {"path": str(args.a), "truncated": a.truncated, **ma.as_dict()},
        "b": {"path": str(args.b), "truncated": b.truncated, **mb.as_dict()},
        "rows": [
            {"key": r.key, "a": _json(r.a), "b": _json(r.b), "better": r.better}
            for r in compare_metrics(ma, mb)
        ],
    }
    text = compare_markdown(ma, mb, args.a.stem, args.b.stem)
    for name, arrays in ((args.a, a), (args.b, b)):
        if arrays.truncated:  # every complete tick was read; the end is missing
            text += (
                f"\n\n*{name.name} is truncated ({arrays.truncation}): its figures cover the part on disk.*"
            )
    emit(args, payload, text)
    return EXIT_OK


def _json(value: float) -> float | None:
    return value if math.isfinite(value) else None


__all__ = ["add_parsers", "cmd_compare", "cmd_review"]
