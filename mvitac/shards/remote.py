"""Dataset folders at URLs, read through fsspec: ``https://`` (and ``http://``), ``s3://``
(s3fs), ``gs://`` (gcsfs) and ``hf://datasets/<repo>/<path>`` (huggingface_hub); the cloud
backends are optional extras (``pip install 'mvitac[s3]'``, ``[gcs]``, ``[hf]``, ``[remote]``).

Every request has a connect and a read timeout and is retried with a growing pause; what still
fails is one line naming the URL (``RemoteError``). Endpoints and credentials come from each
backend's usual environment (``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``/``AWS_PROFILE``,
``GOOGLE_APPLICATION_CREDENTIALS``, ``HF_TOKEN``, ...). The limits, from the environment:

- ``MVITAC_CONNECT_TIMEOUT`` (seconds, default 10) and ``MVITAC_READ_TIMEOUT`` (default 60);
- ``MVITAC_RETRIES`` (tries after the first, default 3) and ``MVITAC_RETRY_PAUSE`` (seconds
  before the first retry, default 1, doubled at each).

``pipe:`` URLs are never run: a dataset folder's names come from its manifest, which is data.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Callable, TypeVar

from ..errors import MissingExtraError, RemoteError, RemoteNotFoundError

T = TypeVar("T")

# scheme -> (the package fsspec needs, the mvitac extra that installs it)
SCHEMES = {"http": (None, None), "https": (None, None), "s3": ("s3fs", "s3"),
           "gs": ("gcsfs", "gcs"), "hf": ("huggingface_hub", "hf")}


def scheme_of(url: object) -> str | None:
    text = str(url)
    scheme, sep, _ = text.partition("://")
    return scheme.lower() if sep and scheme.lower() in SCHEMES else None


def is_dataset_url(url: object) -> bool:
    """A URL that a dataset folder can live at (``https://``, ``s3://``, ``gs://``, ``hf://``)."""
    return scheme_of(url) is not None


def join_url(base: str, *names: str) -> str:
    """``base`` (a folder URL) and names inside it: ``s3://b/tag`` + ``by_video`` + ``x.tar``."""
    return "/".join([base.rstrip("/"), *names])


@dataclass(frozen=True)
class Limits:
    connect: float = 10.0
    read: float = 60.0
    retries: int = 3
    pause: float = 1.0

    @classmethod
    def from_env(cls) -> "Limits":
        def number(name: str, default: float, kind=float):
            text = os.environ.get(name)
            if text is None:
                return default
            try:
                value = kind(text)
            except ValueError:
                raise RemoteError(f"{name}={text!r} is not a number") from None
            if value < 0:
                raise RemoteError(f"{name}={text!r} must not be negative")
            return value

        return cls(number("MVITAC_CONNECT_TIMEOUT", cls.connect),
                   number("MVITAC_READ_TIMEOUT", cls.read),
                   number("MVITAC_RETRIES", cls.retries, int),
                   number("MVITAC_RETRY_PAUSE", cls.pause))


def _storage_options(scheme: str, limits: Limits) -> dict:
    """The timeouts in each backend's own terms (retries are ours: the backend tries once or
    twice, so that a stalled server is not retried for minutes inside one of our tries)."""
    if scheme in ("http", "https"):
        import aiohttp

        return {"client_kwargs": {"timeout": aiohttp.ClientTimeout(
            total=None, sock_connect=limits.connect, sock_read=limits.read)}}
    if scheme == "s3":
        options: dict = {"config_kwargs": {"connect_timeout": limits.connect,
                                           "read_timeout": limits.read,
                                           "retries": {"max_attempts": 2, "mode": "standard"}}}
        endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
        if endpoint:  # botocore reads these too; given explicitly for older versions
            options["endpoint_url"] = endpoint
        return options
    return {}  # gcsfs and huggingface_hub: their own defaults (HF_HUB_DOWNLOAD_TIMEOUT, ...)


def filesystem(url: str):
    """``(fsspec filesystem, path)`` for a dataset URL, or a one-line error: a scheme mvitac does
    not read, or a backend that is not installed."""
    scheme = scheme_of(url)
    if scheme is None:
        raise RemoteError(f"{url}: not a dataset URL (https://, s3://, gs://, hf://datasets/...)")
    if scheme == "hf" and not str(url)[len("hf://"):].startswith("datasets/"):
        raise RemoteError(f"{url}: a dataset folder on the Hub is hf://datasets/<user>/<repo>/<path>")
    package, extra = SCHEMES[scheme]
    try:
        import fsspec

        return fsspec.core.url_to_fs(url, **_storage_options(scheme, Limits.from_env()))
    except ImportError as exc:
        wanted = package or getattr(exc, "name", None) or "aiohttp"
        hint = f"pip install 'mvitac[{extra}]'" if extra else "pip install 'fsspec[http]'"
        raise MissingExtraError(f"reading {scheme}:// URLs needs {wanted}, which is not "
                                f"installed: {hint}") from None


# a missing object, a refusal, or a mistake of ours: trying again changes nothing
_NOT_RETRIED = (FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError,
                TypeError, AttributeError)


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:200]}" if text else type(exc).__name__


def retried(what: str, url: str, call: Callable[[], T], limits: Limits | None = None) -> T:
    """``call()``, tried again after a timeout, a dropped connection or any other failure that
    may pass (not a missing object, not a refusal), pausing 1, 2, 4, ... s (``Limits``)."""
    limits = limits or Limits.from_env()
    for attempt in range(limits.retries + 1):
        try:
            return call()
        except _NOT_RETRIED:
            raise
        except Exception as exc:  # timeouts, resets, 5xx: the backends' exceptions differ
            if attempt == limits.retries:
                raise RemoteError(
                    f"{url}: {what} failed {attempt + 1} times ({_reason(exc)}); check the network "
                    "and the endpoint, or raise MVITAC_READ_TIMEOUT or MVITAC_RETRIES") from None
            time.sleep(limits.pause * 2 ** attempt)
    raise AssertionError("unreachable")


def missing(url: str, what: str = "file") -> RemoteNotFoundError:
    return RemoteNotFoundError(f"{url}: no such {what} (missing, or not readable with these "
                               "credentials)")


def remote_size(url: str) -> int:
    fs, path = filesystem(url)
    fs.invalidate_cache(path)  # s3fs answers from listings it cached: the object may have changed
    try:
        size = retried("asking for its size", url, lambda: fs.size(path))
    except FileNotFoundError:
        raise missing(url) from None
    if size is None:
        raise RemoteError(f"{url}: the server does not say how large it is (no Content-Length)")
    return int(size)


def read_remote_bytes(url: str, start: int | None = None, end: int | None = None) -> bytes:
    """The bytes of ``url`` (``[start, end)`` when given), with the retries."""
    fs, path = filesystem(url)
    try:
        return retried("reading", url, lambda: fs.cat_file(path, start=start, end=end))
    except FileNotFoundError:
        raise missing(url) from None
