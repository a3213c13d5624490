"""The cache directory's files, its locks, and what it holds now.

One key (a structure, see :func:`solvers.indirect.codegen.cache.describe`) owns, in the directory
(``$AUVPLAN_CACHE_DIR/codegen``, default ``~/.cache/auvplan/codegen``):

* ``<key>-<digest>.so`` and ``<key>.json``: the library and its description (the library's
  name, sha256, the key's description and a label), renamed into place, the JSON last;
* ``<key>.job.json``: what to build (description, recipe, label), written by whoever asks for
  the library; removed once it is built;
* ``<key>.lock``: held (``flock``) by the one build of the key for its whole life, so it is free
  exactly when no build of the key runs; lock files are never removed (removing one under a
  waiting ``flock`` would let two builds run);
* ``<key>.status.json``: the running build's pid and stage (``queued``, ``compiling``), trusted
  only while the key's lock is held; ``<key>.failed.json``: why the last build failed;
  ``<key>.log``: the last build's log;
* ``.build-<key>-*``: a running build's own directory (source, objects, temporary files);
* ``slot-<i>.lock``: one per compile that may run at once (setting ``AUVPLAN_MAX_COMPILES``).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

KEY_PATTERN = re.compile(r"^[0-9a-f]{32}$")


def key_of(description: dict[str, Any]) -> str:
    """The key of a structure's description (sha256 hex of its sorted JSON, 32 characters):
    what the cache names its files by, and what a build checks a job file against."""
    text = json.dumps(description, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def cache_dir() -> Path:
    """The cache directory: ``$AUVPLAN_CACHE_DIR`` or ``~/.cache/auvplan``, plus ``codegen``."""
    root = os.environ.get("AUVPLAN_CACHE_DIR") or str(Path.home() / ".cache" / "auvplan")
    return Path(root) / "codegen"


def max_compiles() -> int:
    """Compiles that may run at once across all processes of one cache directory
    (``AUVPLAN_MAX_COMPILES``, default 1; each takes a core for a minute or more)."""
    try:
        return max(1, int(os.environ.get("AUVPLAN_MAX_COMPILES", "1")))
    except ValueError:
        return 1


def compile_nice() -> int:
    """The niceness a build adds to its own (``AUVPLAN_COMPILE_NICE``, default 10: below the
    serving processes, which keep their CPU while a compile runs)."""
    try:
        return min(19, max(0, int(os.environ.get("AUVPLAN_COMPILE_NICE", "10"))))
    except ValueError:
        return 10


class Layout:
    """The paths of one cache directory (see the module)."""

    def __init__(self, directory: Path) -> None:
        self.dir = directory

    def meta(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def job(self, key: str) -> Path:
        return self.dir / f"{key}.job.json"

    def lock(self, key: str) -> Path:
        return self.dir / f"{key}.lock"

    def status(self, key: str) -> Path:
        return self.dir / f"{key}.status.json"

    def failed(self, key: str) -> Path:
        return self.dir / f"{key}.failed.json"

    def log(self, key: str) -> Path:
        return self.dir / f"{key}.log"

    def slot(self, i: int) -> Path:
        return self.dir / f"slot-{i}.lock"

    def build_dirs(self, key: str) -> list[Path]:
        return sorted(self.dir.glob(f".build-{key}-*"))

    def library(self, key: str) -> Path | None:
        """The library the key's JSON names, when both are there (ValueError: a name that is
        not the key's)."""
        meta = self.meta(key)
        if not meta.exists():
            return None
        name = str(json.loads(meta.read_text()).get("library", ""))
        if not (name.startswith(f"{key}-") and name.endswith(".so") and "/" not in name):
            raise ValueError(f"unexpected library name {name!r}")
        lib = self.dir / name
        return lib if lib.exists() else None

    def building(self, key: str) -> bool:
        """Whether a build of the key runs now (its lock is held by some process)."""
        path = self.lock(key)
        if not path.exists():
            return False
        with open(path, "a") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(fh, fcntl.LOCK_UN)
        return False

    def await_build(self, key: str) -> None:
        """Block until no build of the key runs."""
        self.dir.mkdir(parents=True, exist_ok=True)
        with open(self.lock(key), "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_SH)
            fcntl.flock(fh, fcntl.LOCK_UN)

    def keys(self) -> set[str]:
        """The keys the directory knows of (built, asked for, or being built)."""
        out: set[str] = set()
        if not self.dir.is_dir():
            return out
        for path in self.dir.iterdir():
            head = path.name.split(".", 1)[0].split("-", 1)[0]
            if KEY_PATTERN.match(head):
                out.add(head)
        return out

    def report(self) -> list[dict[str, Any]]:
        """What the directory holds, one entry per key: ``state`` (``compiled``, ``queued``,
        ``compiling``, ``failed``, or ``requested``: asked for, no build running), ``label``,
        and for a running build its ``pid`` and ``since`` (Unix time)."""
        out = []
        for key in sorted(self.keys()):
            entry: dict[str, Any] = {"key": key}
            info = read_json(self.meta(key)) or read_json(self.job(key)) or {}
            entry["label"] = info.get("label")
            try:
                compiled = self.library(key) is not None
            except (ValueError, json.JSONDecodeError, OSError):
                compiled = False
            if compiled:
                entry["state"] = "compiled"
            elif self.building(key):
                status = read_json(self.status(key)) or {}
                entry["state"] = status.get("stage", "queued")
                entry["pid"] = status.get("pid")
                entry["since"] = status.get("since")
            elif (failed := read_json(self.failed(key))) is not None:
                entry["state"] = "failed"
                entry["reason"] = failed.get("reason")
            elif self.job(key).exists():
                entry["state"] = "requested"
            else:
                continue
            out.append(entry)
        return out


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object from a file, or None when it is missing or not whole."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (a temporary file in the same directory, renamed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def exclusive(path: Path, *, wait: bool) -> Iterator[bool]:
    """Hold ``flock(LOCK_EX)`` on ``path`` for the block; yields False (nothing held) when
    ``wait`` is False and another process holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
