"""followme: learn a wheelchair's UWB follow-me behaviour from a person.

The code lives in the top-level packages ``recorder`` (the session format), ``trainer`` (learning) and
``app`` (the live system and the CLI); this package carries the version and ``python -m followme``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("followme")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
