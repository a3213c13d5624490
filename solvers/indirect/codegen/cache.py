"""An on-disk cache of CasADi functions compiled to C.

A caller hands over a few VM (virtual machine) ``ca.Function`` objects and a key describing
their structure; :meth:`CompiledCache.lookup` answers at once with the compiled functions when
the library is on disk (checked: its digest, its key and, once per process, its values against
the VM functions), or None while it is not, having asked for it: it writes the key's job
(:mod:`.layout`) and starts the key's build, a detached process of its own
(:mod:`.build`), unless one runs already in any process sharing the directory. The VM
functions serve until a later lookup finds the library; no caller waits for gcc, and no
compile depends on the life of the process that asked for it.

A library whose digest, description or values do not match is deleted and rebuilt, never
loaded. Without a C compiler (or with ``AUVPLAN_CODEGEN=off``) everything stays on the VM,
logged once.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from solvers.indirect.codegen.build import CFLAGS, child_env, compiler
from solvers.indirect.codegen.layout import Layout, cache_dir, key_of, write_json

__all__ = [
    "CACHE",
    "CFLAGS",
    "CompiledCache",
    "cache_dir",
    "compiler",
    "describe",
    "enabled",
    "status",
]

log = logging.getLogger(__name__)

#: Builds one process starts for one key at most (a build stopped by SIGTERM is taken over
#: once; a failing compile is not retried in a loop).
MAX_STARTS = 2
#: Relative tolerance of the check of the compiled functions against the VM ones.
CHECK_RTOL = 1e-9


def switched_off() -> bool:
    """``AUVPLAN_CODEGEN`` is off/0/false/no: neither compiled libraries nor compiles."""
    return os.environ.get("AUVPLAN_CODEGEN", "").lower() in ("off", "0", "false", "no")


def enabled() -> bool:
    """Code generation is on unless switched off, and a compiler exists (to compile; a library
    already in the cache is loaded without one, as in the service's image)."""
    return not switched_off() and compiler() is not None


def describe(structure: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The key (sha256 hex, 32 characters) of a structure, and the description it hashes:
    the structure, the CasADi version and the compiler flags."""
    desc = {"structure": structure, "casadi": str(ca.CasadiMeta.version()), "cflags": list(CFLAGS)}
    plain: dict[str, Any] = json.loads(json.dumps(desc, default=str))
    return key_of(plain), plain


def status(directory: Path | None = None) -> dict[str, Any]:
    """What ``GET /health`` says of compiled functions: ``on`` (not switched off),
    ``compiler`` (one is there to build with; without one, libraries already in the cache are
    still loaded), and ``structures``: each structure of the cache directory with its state
    (:meth:`Layout.report`)."""
    return {
        "on": not switched_off(),
        "compiler": compiler() is not None,
        "structures": Layout(directory or cache_dir()).report(),
    }


@dataclass
class _Entry:
    state: str  # "waiting" (for a build), "ready", "failed"
    functions: tuple[ca.Function, ...] = ()
    build: subprocess.Popen[bytes] | None = None
    seen_running: bool = field(default=False)
    starts: int = 0  # builds this process started for the key


class CompiledCache:
    """Compiled versions of sets of functions, one library per key (see the module)."""

    def __init__(self, directory: Path | None = None) -> None:
        self._dir = directory
        self._entries: dict[str, _Entry] = {}
        self._lock = threading.Lock()
        self._warned = False

    @property
    def directory(self) -> Path:
        return self._dir if self._dir is not None else cache_dir()

    @property
    def layout(self) -> Layout:
        return Layout(self.directory)

    def lookup(
        self,
        structure: dict[str, Any],
        functions: Sequence[ca.Function],
        probe: Sequence[Sequence[Any]],
        recipe: dict[str, Any],
        *,
        background: bool = True,
        label: str | None = None,
    ) -> tuple[ca.Function, ...] | None:
        """The compiled ``functions`` (same names, inputs, outputs) or None for now.

        Parameters
        ----------
        structure : what the functions depend on (JSON-able); with the CasADi version and
            the flags it makes the key.
        functions : the VM functions (to check the compiled ones against).
        probe : one argument list per function, to check the compiled values against.
        recipe : how a child process builds the same functions to generate their C
            (:mod:`solvers.indirect.codegen.source`): ``{"module", "function", "args"}``.
        background : return at once (True), or wait for the build here (False: start-up, CLI).
        label : a short description of the structure for ``/health`` and the logs.
        """
        if switched_off():
            self._warn_once()
            return None
        key, desc = describe(structure)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and entry.state in ("ready", "failed"):
                return entry.functions if entry.state == "ready" else None
        loaded = self._load(key, desc, functions, probe)
        if loaded is not None:
            with self._lock:
                self._entries[key] = _Entry("ready", loaded)
            return loaded
        if not enabled():  # nothing in the cache, and no compiler to build it
            self._warn_once()
            with self._lock:
                self._entries[key] = _Entry("failed")
            return None
        if self._ask(key, desc, recipe, label) == "ended":
            got = self._load(key, desc, functions, probe)  # it may have landed just now
            if got is not None or self._ask_again(key, desc, recipe, label):
                return self._settle(key, got)
        if background:
            return None
        self._wait_for(key)
        return self._settle(key, self._load(key, desc, functions, probe))

    def _settle(
        self, key: str, got: tuple[ca.Function, ...] | None
    ) -> tuple[ca.Function, ...] | None:
        """Record the key's end state in this process: its compiled functions, or the VM."""
        with self._lock:
            self._entries[key] = _Entry("ready", got) if got is not None else _Entry("failed")
        return got

    def wait(self) -> None:
        """Wait for the builds this cache started or found running (tests)."""
        with self._lock:
            keys = [k for k, e in self._entries.items() if e.state == "waiting"]
        for key in keys:
            self._wait_for(key)

    # ------------------------------------------------------------------------ builds
    def _ask(
        self, key: str, desc: dict[str, Any], recipe: dict[str, Any], label: str | None
    ) -> str:
        """Make sure a build of the key runs or has run: ``running`` (this process's or
        another's), ``started`` (now, by this process) or ``ended`` (a build ran and ended
        since the last look: the library is there, or the build failed or was stopped)."""
        layout = self.layout
        with self._lock:
            entry = self._entries.setdefault(key, _Entry("waiting"))
            proc = entry.build
            if proc is not None and proc.poll() is None:
                return "running"
            if layout.building(key):
                entry.seen_running = True
                return "running"
            if proc is not None or entry.seen_running:
                return "ended"
            entry.build = self._start(key, desc, recipe, label)
            entry.starts += 1
            return "started"

    def _ask_again(
        self, key: str, desc: dict[str, Any], recipe: dict[str, Any], label: str | None
    ) -> bool:
        """After a build ended without a library that loads: True (give up: the key stays on
        the VM in this process) when it failed, or when this process has started
        MAX_STARTS builds of the key already; otherwise (the build that ran was stopped, or
        this process's own left the key to it) start another and return False."""
        with self._lock:
            entry = self._entries[key]
            if entry.starts >= MAX_STARTS or self.layout.failed(key).exists():
                return True
            entry.seen_running = False
            entry.build = self._start(key, desc, recipe, label)
            entry.starts += 1
            return False

    def _start(
        self, key: str, desc: dict[str, Any], recipe: dict[str, Any], label: str | None
    ) -> subprocess.Popen[bytes]:
        """Write the key's job and start its build (the caller holds ``_lock``)."""
        job = {"description": desc, "recipe": recipe, "label": label}
        write_json(self.layout.job(key), job)
        return start_build(self.directory, key)

    def _wait_for(self, key: str) -> None:
        """Until no build of the key runs: this process's own, then any other's."""
        with self._lock:
            entry = self._entries.get(key)
            proc = entry.build if entry is not None else None
        if proc is not None:
            proc.wait()
        self.layout.await_build(key)

    # ------------------------------------------------------------------------ the files
    def _load(
        self,
        key: str,
        desc: dict[str, Any],
        functions: Sequence[ca.Function],
        probe: Sequence[Sequence[Any]],
    ) -> tuple[ca.Function, ...] | None:
        layout = self.layout
        meta = layout.meta(key)
        lib: Path | None = None
        try:
            lib = layout.library(key)
            if lib is None:
                return None
            info = json.loads(meta.read_text())
            digest = hashlib.sha256(lib.read_bytes()).hexdigest()
            if info.get("description") != desc or info.get("sha256") != digest:
                raise ValueError("description or digest differ")
            compiled = tuple(ca.external(f.name(), str(lib)) for f in functions)
            for vm, c, args in zip(functions, compiled, probe, strict=True):
                _check_same(vm, c, args)
        except (OSError, ValueError, RuntimeError, json.JSONDecodeError) as exc:
            log.warning("compiled library of %s rejected (%s): rebuilt", key, exc)
            for path in (meta, lib):
                if path is not None:
                    path.unlink(missing_ok=True)
            return None
        return compiled

    def _warn_once(self) -> None:
        if not self._warned:
            self._warned = True
            log.info("no C compiler or AUVPLAN_CODEGEN=off: CasADi functions run on the VM")


def start_build(directory: Path, key: str) -> subprocess.Popen[bytes]:
    """Start the key's build, detached: its own session, no terminal, its log in the cache
    directory; it outlives this process (see :mod:`.build`)."""
    directory.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "solvers.indirect.codegen", "build", "--dir", str(directory), key]
    with open(directory / f"{key}.log", "ab") as out:
        return subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=child_env(),
            start_new_session=True,
            close_fds=True,
        )


def _check_same(vm: ca.Function, compiled: ca.Function, args: Sequence[Any]) -> None:
    """Raise ValueError unless the compiled function gives the VM's values on ``args``."""
    if compiled.n_in() != vm.n_in() or compiled.n_out() != vm.n_out():
        raise ValueError(f"{vm.name()}: inputs or outputs differ")
    want = vm.call(list(args))
    got = compiled.call(list(args))
    for a, b in zip(want, got, strict=True):
        x, y = np.asarray(a), np.asarray(b)
        scale = float(np.max(np.abs(x))) if x.size else 0.0
        if x.shape != y.shape or not np.allclose(x, y, rtol=CHECK_RTOL, atol=CHECK_RTOL * scale):
            raise ValueError(f"{vm.name()}: values differ from the VM's")


#: The process's cache (its directory read from the environment at each use).
CACHE = CompiledCache()
