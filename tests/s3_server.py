"""A real S3 API server for tests: moto's server mode on a free 127.0.0.1 port, stopped after.

Commands reach it through the standard AWS environment (``AWS_ENDPOINT_URL`` and dummy credentials),
exactly as a user's shell would point them at MinIO or a lab's server; nothing is mocked in the client.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

BUCKET = "fleet"


@contextmanager
def s3_server(own_process: bool = False) -> Iterator[str]:
    """Serve S3 on 127.0.0.1; yields the endpoint URL, with the AWS environment set to reach it.

    ``own_process``: moto in a process of its own (``python -m moto.server``), so that its request
    handling does not share this process's interpreter lock (what a benchmark of a client needs).
    """
    if own_process:
        with _moto_process() as endpoint, _environment(endpoint):
            yield endpoint
        return
    from moto.server import ThreadedMotoServer

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    try:
        with _environment(f"http://{host}:{port}") as endpoint:
            yield endpoint
    finally:
        server.stop()


@contextmanager
def _moto_process() -> Iterator[str]:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    process = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    endpoint = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                urllib.request.urlopen(f"{endpoint}/moto-api/", timeout=1)
                break
            except OSError:
                if time.monotonic() > deadline or process.poll() is not None:
                    raise RuntimeError("moto's server did not start") from None
                time.sleep(0.1)
        yield endpoint
    finally:
        process.terminate()
        process.wait(timeout=10)


@contextmanager
def _environment(endpoint: str) -> Iterator[str]:
    saved = {k: os.environ.get(k) for k in _ENV}
    os.environ.update(
        {
            "AWS_ENDPOINT_URL": endpoint,
            "AWS_ACCESS_KEY_ID": "followme-test",
            "AWS_SECRET_ACCESS_KEY": "followme-test-secret",
            "AWS_DEFAULT_REGION": "us-east-1",
            "AWS_CONFIG_FILE": os.devnull,
            "AWS_SHARED_CREDENTIALS_FILE": os.devnull,
        }
    )
    try:
        # moto keeps its buckets in its process's memory, across servers: start from nothing
        urllib.request.urlopen(
            urllib.request.Request(f"{endpoint}/moto-api/reset", method="POST"), timeout=10
        )
        client().create_bucket(Bucket=BUCKET)
        yield endpoint
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


_ENV = (
    "AWS_ENDPOINT_URL",
    "AWS_ACCESS_KEY_ID",
    "AWS_SECRET_ACCESS_KEY",
    "AWS_DEFAULT_REGION",
    "AWS_CONFIG_FILE",
    "AWS_SHARED_CREDENTIALS_FILE",
)


def client() -> Any:
    from app.fleet.objectstore import s3_client

    return s3_client()


def keys(prefix: str = "") -> list[str]:
    """Every object key in the test bucket under ``prefix``."""
    out: list[str] = []
    for page in client().get_paginator("list_objects_v2").paginate(Bucket=BUCKET, Prefix=prefix):
        out += [item["Key"] for item in page.get("Contents", [])]
    return sorted(out)
