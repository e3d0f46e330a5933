"""A real S3 API server for tests: moto's server mode on a free 127.0.0.1 port, stopped after.

Commands reach it through the standard AWS environment (``AWS_ENDPOINT_URL`` and dummy credentials),
exactly as a user's shell would point them at MinIO or a lab's server; nothing is mocked in the client.
"""

from __future__ import annotations

import os
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

BUCKET = "fleet"


@contextmanager
def s3_server() -> Iterator[str]:
    """Serve S3 on 127.0.0.1; yields the endpoint URL, with the AWS environment set to reach it."""
    from moto.server import ThreadedMotoServer

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    endpoint = f"http://{host}:{port}"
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
        # moto keeps its buckets in this process's memory, across servers: start from nothing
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
        server.stop()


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
