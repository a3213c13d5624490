"""Access: API keys, the caller of a request, per-key request rates, and the start-up check
that keeps an anonymous service off the network unless that is asked for.

* Keys: ``AUVPLAN_API_KEYS_FILE`` names a file of ``<key-id> <sha256 of the key, hex>`` lines
  (blank lines and ``#`` comments allowed). The service holds only the digests: a presented
  key is hashed and compared with every digest in constant time (``hmac.compare_digest``,
  no early exit), and only its id is ever logged or stored.
* The caller: :func:`caller` is a dependency of every router but the public ones (/health,
  /docs, /openapi.json, the page and its static files). It answers 401 (problem+json,
  ``WWW-Authenticate: Bearer``) without a valid ``Authorization: Bearer <key>`` and returns
  the key's id, which owns what the request creates. Without a keys file every caller is the
  anonymous owner ``""``.
* Rates: a token bucket per key (``AUVPLAN_RATE_LIMIT`` requests/s, ``AUVPLAN_RATE_BURST`` at
  once), taken before the request reaches admission control (the worker queue, the job
  queue): 429 with ``Retry-After`` when empty, so one client cannot starve the others. The
  shared 503 back-pressure stays behind it. The buckets are this process's
  (:class:`LocalBuckets`), or, with a shared store, every replica's
  (``service.work.jobs.pg_rates``), so a key's quota is its quota whatever the replicas.
* Safe defaults: without a keys file the service refuses to start bound to a non-loopback
  address unless ``AUVPLAN_ALLOW_ANONYMOUS=true``.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import ipaddress
import logging
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, Protocol

from fastapi import Depends, FastAPI, Request
from fastapi.responses import JSONResponse

from service.config import Settings, get_settings
from service.errors import PROBLEM_JSON, problem_response

log = logging.getLogger(__name__)

KEYS_SETTING = "AUVPLAN_API_KEYS_FILE"
ANONYMOUS_SETTING = "AUVPLAN_ALLOW_ANONYMOUS"
#: The owner of what an anonymous service creates.
ANONYMOUS = ""
#: The OpenAPI name of the bearer scheme.
SCHEME = "bearerAuth"

_KEY_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_DIGEST = re.compile(r"^[0-9a-fA-F]{64}$")
_LINE_FORMAT = "expected '<key-id> <sha256 of the key, 64 hex digits>'"


class AccessConfigError(Exception):
    """The access settings cannot be served (a bad keys file, an exposed anonymous service)."""


class Unauthorized(Exception):
    """No valid API key with the request."""

    def __init__(self, detail: str, invalid: bool) -> None:
        super().__init__(detail)
        self.detail = detail
        self.invalid = invalid  # a key was presented (and is wrong), not just missing


class RateLimited(Exception):
    """The key's bucket is empty."""

    def __init__(self, key_id: str, retry_after: int, rate: float, burst: int) -> None:
        super().__init__(f"API key {key_id!r} is over its rate")
        self.key_id = key_id
        self.retry_after = retry_after
        self.rate = rate
        self.burst = burst


# -- the keys file


def digest(key: str) -> str:
    """The hex SHA-256 of a key, as the keys file holds it."""
    return hashlib.sha256(key.encode()).hexdigest()


def parse_keys(text: str, source: str) -> dict[str, bytes]:
    """Key id -> SHA-256 digest (32 bytes) from a keys file's text. AccessConfigError names
    the first malformed line by number (never by content: it might hold a key)."""
    keys: dict[str, bytes] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        where = f"{KEYS_SETTING} ({source}), line {number}"
        if len(parts) != 2:
            raise AccessConfigError(f"{where}: {len(parts)} fields; {_LINE_FORMAT}")
        key_id, hexdigest = parts
        if not _KEY_ID.match(key_id):
            raise AccessConfigError(
                f"{where}: the key id must be 1 to 64 of A-Z a-z 0-9 . _ - (starting with a "
                f"letter or digit); {_LINE_FORMAT}"
            )
        if not _DIGEST.match(hexdigest):
            raise AccessConfigError(
                f"{where}: the digest of key {key_id!r} is not 64 hex digits; {_LINE_FORMAT}"
            )
        if key_id in keys:
            raise AccessConfigError(f"{where}: key id {key_id!r} appears twice")
        keys[key_id] = bytes.fromhex(hexdigest)
    if not keys:
        raise AccessConfigError(f"{KEYS_SETTING} ({source}) holds no keys; {_LINE_FORMAT}")
    return keys


def load_keys(path: str) -> dict[str, bytes]:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AccessConfigError(f"{KEYS_SETTING}: cannot read {path}: {exc}") from exc
    return parse_keys(text, path)


# -- the bind address of an anonymous service


def is_loopback(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a name other than localhost may resolve to anything


def bind_hosts(settings: Settings, argv: Sequence[str], env: dict[str, str]) -> list[str]:
    """The addresses the server may bind: AUVPLAN_HOST, and uvicorn's ``--host`` (or
    UVICORN_HOST) when it was started from uvicorn's command line."""
    hosts = [settings.host]
    for i, arg in enumerate(argv):
        if arg == "--host" and i + 1 < len(argv):
            hosts.append(argv[i + 1])
        elif arg.startswith("--host="):
            hosts.append(arg.split("=", 1)[1])
    if "UVICORN_HOST" in env:
        hosts.append(env["UVICORN_HOST"])
    return hosts


def check_anonymous(
    settings: Settings, argv: Sequence[str] | None = None, env: dict[str, str] | None = None
) -> None:
    """AccessConfigError when an anonymous service would bind a non-loopback address."""
    if settings.allow_anonymous:
        return
    hosts = bind_hosts(
        settings, sys.argv if argv is None else argv, dict(os.environ) if env is None else env
    )
    exposed = [h for h in hosts if not is_loopback(h)]
    if exposed:
        raise AccessConfigError(
            f"refusing to serve without API keys on {exposed[0]!r} (not a loopback address): "
            f"set {KEYS_SETTING} to a file of API keys, or {ANONYMOUS_SETTING}=true to serve "
            "anyone who can reach the port"
        )


# -- keys and buckets at run time


class TokenBucket:
    """``burst`` tokens, refilled at ``rate`` per second; a request takes one."""

    def __init__(self, rate: float, burst: int, now: float) -> None:
        self.rate = rate
        self.burst = burst
        self.tokens = float(burst)
        self.stamp = now

    def take(self, now: float) -> float:
        """0 if a token was taken, else the seconds until one will be there."""
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens >= 1:
            self.tokens -= 1
            return 0.0
        return (1 - self.tokens) / self.rate


class Buckets(Protocol):
    """One token bucket per key, wherever they are kept."""

    #: Whether :meth:`take` may block (a database): then it is called in a thread.
    blocking: bool

    def take(self, key_id: str, rate: float, burst: int) -> float:
        """Take a token of ``key_id``'s bucket (``burst`` tokens, refilled at ``rate``/s):
        0 if taken, else the seconds until one will be there."""
        ...


class LocalBuckets:
    """The buckets of this process (one replica's count)."""

    blocking = False

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._buckets: dict[str, TokenBucket] = {}

    def take(self, key_id: str, rate: float, burst: int) -> float:
        now = self.clock()
        bucket = self._buckets.get(key_id)
        if bucket is None:
            bucket = self._buckets[key_id] = TokenBucket(rate, burst, now)
        return bucket.take(now)


class Access:
    """The keys (None: anonymous) and one token bucket per key."""

    def __init__(
        self,
        keys: dict[str, bytes] | None,
        rate: float = 0.0,
        burst: int = 1,
        clock: Callable[[], float] = time.monotonic,
        buckets: Buckets | None = None,
    ) -> None:
        self.keys = keys
        self.rate = rate
        self.burst = burst
        self.clock = clock
        self.buckets: Buckets = buckets if buckets is not None else LocalBuckets(clock)

    @classmethod
    def load(cls, settings: Settings) -> Access:
        """The keys of the keys file, or anonymous without one."""
        if not settings.api_keys_file:
            return cls(None)
        keys = load_keys(settings.api_keys_file)
        return cls(keys, settings.rate_limit, settings.rate_burst)

    @classmethod
    def from_settings(cls, settings: Settings) -> Access:
        """At start-up: :meth:`load`, and without keys check that anonymous service is
        allowed where the server binds (AccessConfigError if not)."""
        if not settings.api_keys_file:
            check_anonymous(settings)
            log.warning("no %s: serving anonymously", KEYS_SETTING)
        access = cls.load(settings)
        if access.keys is not None:
            log.info("%d API keys: %s", len(access.keys), ", ".join(sorted(access.keys)))
        return access

    @property
    def enabled(self) -> bool:
        return self.keys is not None

    def identify(self, authorization: str | None) -> str:
        """The id of the key in an ``Authorization`` header; Unauthorized if none matches."""
        assert self.keys is not None
        if not authorization:
            raise Unauthorized("an API key is required: send 'Authorization: Bearer <key>'", False)
        scheme, _, token = authorization.partition(" ")
        token = token.strip()
        if scheme.lower() != "bearer" or not token:
            raise Unauthorized("the Authorization header must be 'Bearer <key>'", True)
        presented = hashlib.sha256(token.encode("utf-8", "surrogateescape")).digest()
        found: str | None = None
        for key_id, expected in self.keys.items():  # every digest compared: no early exit
            if hmac.compare_digest(presented, expected):
                found = key_id
        if found is None:
            raise Unauthorized("the API key is not valid", True)
        return found

    def admit(self, key_id: str) -> None:
        """Take a token from the key's bucket; RateLimited when it is empty."""
        if self.rate <= 0:
            return
        wait = self.buckets.take(key_id, self.rate, self.burst)
        if wait > 0:
            raise RateLimited(key_id, max(1, math.ceil(wait)), self.rate, self.burst)


def get_access(request: Request) -> Access:
    access: Access | None = getattr(request.app.state, "access", None)
    if access is None:  # an app not started through its lifespan (in-process tests)
        settings: Settings | None = getattr(request.app.state, "settings", None)
        access = request.app.state.access = Access.load(settings or get_settings())
    return access


async def caller(request: Request) -> str:
    """The id of the request's API key (``""`` when the service is anonymous): a router
    dependency (401 without a valid key, 429 over the key's rate). Cached per request, so a
    route may declare it again to learn who is calling."""
    access = get_access(request)
    if not access.enabled:
        return ANONYMOUS
    key_id = access.identify(request.headers.get("authorization"))
    if access.buckets.blocking:
        await asyncio.to_thread(access.admit, key_id)
    else:
        access.admit(key_id)
    request.state.key_id = key_id
    return key_id


Caller = Annotated[str, Depends(caller)]


# -- errors and the OpenAPI document


def install(app: FastAPI) -> None:
    """Register the 401 and 429 problem+json answers."""

    @app.exception_handler(Unauthorized)
    async def _unauthorized(_: Request, exc: Unauthorized) -> JSONResponse:
        challenge = 'Bearer error="invalid_token"' if exc.invalid else "Bearer"
        return problem_response(
            401,
            exc.detail,
            type_="/problems/unauthorized",
            extra={"title": "Unauthorized"},
            headers={"WWW-Authenticate": challenge},
        )

    @app.exception_handler(RateLimited)
    async def _limited(_: Request, exc: RateLimited) -> JSONResponse:
        log.info("API key %s rate-limited (retry after %d s)", exc.key_id, exc.retry_after)
        return problem_response(
            429,
            f"this API key is over its rate of {exc.rate:g} requests/s (bursts of "
            f"{exc.burst}); retry after {exc.retry_after} s",
            type_="/problems/rate-limited",
            extra={"title": "Too many requests"},
            headers={"Retry-After": str(exc.retry_after)},
        )


_PUBLIC_PATHS = frozenset({"/health"})


def document_access(schema: dict[str, Any]) -> dict[str, Any]:
    """Declare the bearer scheme and, on every operation that needs a key, the scheme, the
    401 and the 429 (for a service with keys; an anonymous one has neither)."""
    ref = {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}}
    components = schema.setdefault("components", {})
    components.setdefault("securitySchemes", {})[SCHEME] = {
        "type": "http",
        "scheme": "bearer",
        "description": "an API key of the service's keys file (AUVPLAN_API_KEYS_FILE)",
    }
    for path, operations in schema.get("paths", {}).items():
        if path in _PUBLIC_PATHS:
            continue
        for operation in operations.values():
            operation["security"] = [{SCHEME: []}]
            responses = operation.setdefault("responses", {})
            responses["401"] = {
                "description": "no valid API key",
                "content": ref,
                "headers": {"WWW-Authenticate": {"required": True, "schema": {"type": "string"}}},
            }
            responses["429"] = {
                "description": "this API key is over its rate; see Retry-After",
                "content": ref,
                "headers": {
                    "Retry-After": {
                        "description": "seconds after which to try again",
                        "required": True,
                        "schema": {"type": "integer", "minimum": 1},
                    }
                },
            }
    return schema
