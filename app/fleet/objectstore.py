"""``s3://BUCKET/PREFIX`` locations and the S3 client, through boto3.

boto3 rather than obstore or s3fs: it is the reference client of the S3 API, so it reads the standard
AWS configuration the way every other tool on a user's machine does (``AWS_ACCESS_KEY_ID`` …,
``~/.aws/credentials`` and ``~/.aws/config`` with profiles, ``AWS_ENDPOINT_URL`` /
``AWS_ENDPOINT_URL_S3`` for MinIO, Ceph or a lab's own server), its transfer manager does multipart
uploads (an object appears only when its last part is committed: a killed upload is never visible),
and it exposes the conditional writes (``If-Match`` / ``If-None-Match``) that keep the fleet index
consistent when chairs sync at once. Credentials never come from the command line; ``--endpoint``
only says where the server is, for a user without an AWS config file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

SCHEME = "s3://"


class ObjectStoreError(OSError):
    """The object store refused or failed (the message names the bucket, key and the server's reason)."""


@dataclass(frozen=True)
class S3Location:
    """A bucket and a key prefix (no leading or trailing ``/``; empty: the bucket's root)."""

    bucket: str
    prefix: str = ""

    @classmethod
    def parse(cls, url: str) -> S3Location:
        """``s3://bucket/some/prefix`` (``ValueError`` naming what is wrong)."""
        if not url.startswith(SCHEME):
            raise ValueError(f"{url!r}: expected s3://BUCKET/PREFIX")
        bucket, _, prefix = url[len(SCHEME) :].partition("/")
        if not bucket:
            raise ValueError(f"{url!r}: no bucket after s3://")
        return cls(bucket, prefix.strip("/"))

    def key(self, *parts: str) -> str:
        """The key of ``parts`` under the prefix."""
        return "/".join(p.strip("/") for p in (self.prefix, *parts) if p.strip("/"))

    def url(self, key: str | None = None) -> str:
        return f"{SCHEME}{self.bucket}/{key if key is not None else self.prefix}".rstrip("/")

    def child(self, *parts: str) -> S3Location:
        return S3Location(self.bucket, self.key(*parts))


def is_s3(path: object) -> bool:
    """Whether ``path`` (text or a path) names an object-store location."""
    return isinstance(path, str) and path.startswith(SCHEME)


def s3_client(endpoint: str | None = None) -> Any:
    """A boto3 S3 client: the standard AWS environment and files, ``endpoint`` when given.

    boto3 itself honours ``AWS_ENDPOINT_URL`` (and ``AWS_ENDPOINT_URL_S3``); ``FOLLOWME_S3_ENDPOINT``
    is not read, so there is one way to say it. A region defaults to ``us-east-1`` when none is
    configured (S3-compatible servers ignore it; boto3 refuses to sign without one).
    """
    import boto3
    from botocore.config import Config

    session = boto3.session.Session()
    region = session.region_name or os.environ.get("AWS_DEFAULT_REGION") or "us-east-1"
    config = Config(retries={"max_attempts": 5, "mode": "standard"}, s3={"addressing_style": "path"})
    return session.client("s3", endpoint_url=endpoint or None, region_name=region, config=config)


def error_text(exc: BaseException, what: str) -> str:
    """``what``: the server's code and message, for an error a user can act on."""
    response = getattr(exc, "response", None)
    if isinstance(response, dict):
        error = response.get("Error", {})
        return f"{what}: {error.get('Code', '?')}: {error.get('Message', '') or exc}"
    return f"{what}: {exc}"


def error_code(exc: BaseException) -> str:
    response = getattr(exc, "response", None)
    return str(response.get("Error", {}).get("Code", "")) if isinstance(response, dict) else ""


__all__ = ["SCHEME", "ObjectStoreError", "S3Location", "error_code", "error_text", "is_s3", "s3_client"]
