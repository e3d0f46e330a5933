"""The ``followme`` command line: one module a group of commands, :mod:`app.cli.followme` the entry."""

from app.cli.followme import main

__all__ = ["main"]
