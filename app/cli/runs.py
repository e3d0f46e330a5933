"""Where a study's runs execute: ``--ray [auto|ADDRESS]`` and ``--threads-per-task``, shared by
``followme table2``, ``dagger``, ``evaluate`` and ``robustness``.

Without ``--ray`` a study runs as it always did (one run after another, or ``robustness``'s pool of
``--workers``). :func:`study_runner` opens the runner with the progress on stderr; :func:`report_failures`
turns a study that lost tasks into the output every command gives then: the failed tasks by name (with
``--json`` one object), exit 1, the finished ones kept on disk.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from app.cli.common import EXIT_FAILURE, BadInputError, emit, positive_int

if TYPE_CHECKING:
    from app.experiments.runs import StderrProgress, TaskRunner, TasksFailedError


def ray_address(text: str) -> str:
    """``auto``, ``ray://HOST:PORT`` or ``HOST:PORT``."""
    value = text.strip()
    if value.lower() == "auto":
        return "auto"
    host, colon, port = value.removeprefix("ray://").rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(
            f"expected auto, ray://HOST:10001 or HOST:6379 (a Ray head), got {text!r}"
        )
    return value


def add_runner_options(parser: argparse.ArgumentParser) -> None:
    """``--ray``, ``--ray-working-dir`` and ``--threads-per-task``."""
    parser.add_argument(
        "--ray",
        type=ray_address,
        nargs="?",
        const="auto",
        default=None,
        metavar="auto|ADDRESS",
        help="run the independent runs as Ray tasks: auto (or no value) starts a local Ray on this "
        "machine's cores; ray://HOST:10001 or HOST:6379 uses a running cluster (docs/fleet.md). "
        "Needs pip install -e '.[fleet]'",
    )
    parser.add_argument(
        "--ray-working-dir",
        default=None,
        metavar="DIR",
        help="with --ray ADDRESS: ship this folder (the followme checkout) to the cluster's workers as "
        "their runtime_env working_dir, for workers without followme installed",
    )
    parser.add_argument(
        "--threads-per-task",
        type=positive_int,
        default=1,
        metavar="N",
        help="torch threads (and Ray CPUs) per run (default 1: these small nets gain nothing from more)",
    )


@contextmanager
def study_runner(args: argparse.Namespace, workers: int = 1, unit: str = "run") -> Iterator[TaskRunner]:
    """The runner the options ask for, with finished runs counted on stderr; closed (a local Ray
    stopped, a cluster disconnected) when the study ends."""
    from app.experiments.runs import RunnerSettings, StderrProgress, open_runner

    ray = getattr(args, "ray", None)
    if ray is not None and importlib.util.find_spec("ray") is None:
        raise BadInputError("--ray: Ray is not installed; pip install -e '.[fleet]' (or pip install ray)")
    try:
        settings = RunnerSettings(
            ray=ray,
            workers=workers,
            threads_per_task=args.threads_per_task,
            working_dir=getattr(args, "ray_working_dir", None),
        )
    except ValueError as exc:
        raise BadInputError(str(exc)) from exc
    progress = StderrProgress(unit=unit)
    # Ray prints its workers' output and its own notices (a task retried) on the driver's stdout: send
    # them to stderr while the study runs, so that --json's object is all that stdout gets.
    with contextlib.ExitStack() as stack:
        if ray is not None:
            stack.enter_context(contextlib.redirect_stdout(sys.stderr))
        stack.callback(progress.close)
        try:
            runner = open_runner(settings, progress)
        except ConnectionError as exc:
            raise BadInputError(str(exc)) from exc
        stack.callback(runner.close)
        yield runner


def expect(runner: TaskRunner, tasks: int) -> None:
    """Tell the runner's progress how many runs the study will have (for ``[k/N]``)."""
    progress: StderrProgress | Any = runner.progress
    if hasattr(progress, "expect"):
        progress.expect(tasks)


def report_failures(args: argparse.Namespace, error: TasksFailedError) -> int:
    """The failed runs by name (stdout: text, or one JSON object with ``--json``); exit 1."""
    payload = {**error.as_dict(), "exit_code": EXIT_FAILURE}
    lines = [f"followme {args.command}: {error}"]
    lines += [f"  FAILED {f.name} ({f.attempts} attempts): {f.error}" for f in error.failures]
    lines.append(f"  {len(error.finished)} finished runs are kept on disk; run the command again to resume")
    emit(args, payload, "\n".join(lines))
    return EXIT_FAILURE


__all__ = ["add_runner_options", "expect", "ray_address", "report_failures", "study_runner"]
