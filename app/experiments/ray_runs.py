"""A study's tasks as Ray tasks: on a local Ray (``--ray auto``) or an existing cluster (``--ray ADDRESS``).

Ray is an optional extra (``pip install -e '.[fleet]'``); nothing imports it unless ``--ray`` is given.

- ``auto`` starts a Ray of this machine's own (``ray.init(address="local")``: a new instance even if
  another one runs here, with every core, no dashboard, Ray's own messages at warning level on stderr)
  and stops it when the study ends. Its ports are on this machine's address (Ray on Linux resolves
  127.0.0.1 to the routable address and has no loopback-only mode); nothing else joins it.
- ``ray://HOST:10001`` (Ray Client) or ``HOST:6379`` (the head's GCS, from a machine in the cluster)
  connects to a cluster someone started with ``ray start --head``; the study disconnects at the end and
  leaves the cluster running. Its workers need followme and its dependencies installed, or the code
  shipped with ``runtime_env={"working_dir": ...}`` (``--ray-working-dir``, see docs/fleet.md).

Each task reserves ``threads_per_task`` CPUs (torch then runs on that many threads), and Ray retries it
once when it raises or its worker dies (``max_retries=1, retry_exceptions=True``), then the runner
records it as failed by name and the study goes on. Results come back as tasks end (``ray.wait``), so
the progress counts them as they finish, not in submission order.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from app.experiments.runs import (
    Failure,
    ProgressCallback,
    RunnerSettings,
    Task,
    TaskRunner,
    describe_error,
    execute_task,
)

WORKING_DIR_EXCLUDES = [".git", ".venv", "*.mcap", "*.png", "**/__pycache__", "followme.egg-info"]
"""What ``--ray-working-dir`` leaves out of the upload (recordings, figures, the local venv)."""


@dataclass(frozen=True)
class RayStartup:
    """How long the connection took: ``ray.init`` (start or connect) and, once known, the first task."""

    init_s: float
    local: bool


def connect(settings: RunnerSettings) -> RayStartup:
    """Start a local Ray or connect to ``settings.ray``; raises ``ConnectionError`` naming the address."""
    import time

    import ray

    assert settings.ray is not None
    started = time.perf_counter()
    common: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": True}
    if settings.working_dir is not None:
        common["runtime_env"] = {"working_dir": settings.working_dir, "excludes": WORKING_DIR_EXCLUDES}
    local = settings.ray.strip().lower() == "auto"
    try:
        if local:
            ray.init(
                address="local",
                num_cpus=settings.cpus or os.cpu_count() or 1,
                include_dashboard=False,
                **common,
            )
        else:
            ray.init(address=settings.ray, **common)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ConnectionError(f"--ray {settings.ray}: cannot start or reach Ray: {exc}") from exc
    return RayStartup(time.perf_counter() - started, local)


class RayRunner(TaskRunner):
    """Each task a Ray task (one per ``threads_per_task`` CPUs), retried once by Ray."""

    def __init__(self, settings: RunnerSettings, progress: ProgressCallback | None = None) -> None:
        super().__init__(settings, progress)
        import ray

        self.startup = connect(settings)
        self._remote = ray.remote(execute_task).options(
            num_cpus=settings.threads_per_task,
            max_retries=settings.retries,
            retry_exceptions=True,
        )

    def _launch(self, tasks: Sequence[Task]) -> Iterator[tuple[str, Any]]:
        import ray

        refs = {self._remote.remote(task, self.settings.threads_per_task): task for task in tasks}
        pending = list(refs)
        attempts = self.settings.retries + 1
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                task = refs[ref]
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # the task raised, on every attempt
                    cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                    yield task.name, Failure(task.name, describe_error(cause), attempts)
                except ray.exceptions.RayError as exc:  # its worker or node died, on every attempt
                    yield task.name, Failure(task.name, describe_error(exc), attempts)
                else:
                    yield task.name, result

    def close(self) -> None:
        import ray

        if ray.is_initialized():
            ray.shutdown()


__all__ = ["WORKING_DIR_EXCLUDES", "RayRunner", "RayStartup", "connect"]
