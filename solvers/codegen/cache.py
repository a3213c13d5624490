"""An on-disk cache of CasADi functions compiled to C.

A caller hands over a few VM (virtual machine) ``ca.Function`` objects and a key describing
their structure; :meth:`CompiledCache.lookup` answers at once with the compiled functions when
the library is on disk (checked: its digest, its key and, once per process, its values against
the VM functions), or None while it is not, having started the compiler in a background
thread. The VM functions serve until the next lookup finds the library; no caller waits for
gcc.

Files, in the cache directory (setting ``AUVPLAN_CACHE_DIR``, default ``~/.cache/auvplan``,
under ``codegen/``): ``<key>-<digest>.so`` and ``<key>.json`` (the key's description, the
library's name and its sha256; the digest in the name keeps a rebuilt library apart from one
a process has loaded already, which ``dlopen`` would hand back again). Both are written under
temporary names and renamed into place, the JSON last, so a reader sees either nothing or a
whole pair; a lock file (``flock``) lets one compile run at a time, in one process of many,
while the others go on with the VM. A library whose digest, description or values do not
match is deleted and rebuilt, never loaded. Without a C compiler (or with
``AUVPLAN_CODEGEN=off``) everything stays on the VM, logged once.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import hashlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

log = logging.getLogger(__name__)

#: gcc flags: -O1 measured 7.5x faster than the VM on the shooting Jacobian, compiled in ~35 s
#: (-O0: 12 s but slower than the VM; -O2/-O3 compile for minutes on 4 MB of generated C).
CFLAGS: tuple[str, ...] = ("-O1", "-shared", "-fPIC")
#: Seconds a compile may take before it is abandoned (the VM goes on serving).
COMPILE_TIMEOUT = 900.0
#: Relative tolerance of the check of the compiled functions against the VM ones.
CHECK_RTOL = 1e-9


def cache_dir() -> Path:
    """The cache directory: ``$AUVPLAN_CACHE_DIR`` or ``~/.cache/auvplan``, plus ``codegen``."""
    root = os.environ.get("AUVPLAN_CACHE_DIR") or str(Path.home() / ".cache" / "auvplan")
    return Path(root) / "codegen"


def switched_off() -> bool:
    """``AUVPLAN_CODEGEN`` is off/0/false/no: neither compiled libraries nor compiles."""
    return os.environ.get("AUVPLAN_CODEGEN", "").lower() in ("off", "0", "false", "no")


def enabled() -> bool:
    """Code generation is on unless switched off, and a compiler exists (to compile; a library
    already in the cache is loaded without one, as in the service's image)."""
    return not switched_off() and compiler() is not None


def compiler() -> str | None:
    """The C compiler (``$CC`` or gcc or cc on the PATH), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and (path := shutil.which(name)):
            return path
    return None


def describe(structure: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The key (sha256 hex, 32 characters) of a structure, and the description it hashes:
    the structure, the CasADi version and the compiler flags."""
    desc = {"structure": structure, "casadi": str(ca.CasadiMeta.version()), "cflags": list(CFLAGS)}
    text = json.dumps(desc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32], json.loads(text)


@dataclass
class _Entry:
    state: str  # "compiling", "ready", "failed"
    functions: tuple[ca.Function, ...] = ()


class CompiledCache:
    """Compiled versions of sets of functions, one library per key (see the module)."""

    def __init__(self, directory: Path | None = None) -> None:
        self._dir = directory
        self._entries: dict[str, _Entry] = {}
        self._lock = threading.Lock()
        self._threads: dict[str, threading.Thread] = {}
        self._warned = False

    @property
    def directory(self) -> Path:
        return self._dir if self._dir is not None else cache_dir()

    def lookup(
        self,
        structure: dict[str, Any],
        functions: Sequence[ca.Function],
        probe: Sequence[Sequence[Any]],
        recipe: dict[str, Any],
        *,
        background: bool = True,
    ) -> tuple[ca.Function, ...] | None:
        """The compiled ``functions`` (same names, inputs, outputs) or None for now.

        Parameters
        ----------
        structure : what the functions depend on (JSON-able); with the CasADi version and
            the flags it makes the key.
        functions : the VM functions (to check the compiled ones against).
        probe : one argument list per function, to check the compiled values against.
        recipe : how a child process builds the same functions to generate their C
            (:mod:`solvers.codegen.source`): ``{"module", "function", "args"}``.
        background : compile in a thread (True) or here, waiting (False: start-up, CLI).
        """
        if switched_off():
            self._warn_once()
            return None
        key, desc = describe(structure)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and entry.state == "ready":
                return entry.functions
            if entry is not None and entry.state == "failed":
                return None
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
        with self._lock:
            job = self._threads.get(key)
            running = job is not None and job.is_alive()
        if job is not None and running:
            if background:
                return None
            job.join()
            return self.lookup(structure, functions, probe, recipe, background=True)
        with self._lock:
            job = threading.Thread(
                target=self._compile, args=(key, desc, recipe), name=f"codegen-{key[:8]}"
            )
            self._threads[key] = job
            self._entries[key] = _Entry("compiling")
            job.daemon = True
            job.start()
        if not background:
            job.join()
            return self.lookup(structure, functions, probe, recipe, background=True)
        return None

    def wait(self, timeout: float | None = None) -> None:
        """Wait for the running compiles (tests, the CLI)."""
        for job in list(self._threads.values()):
            job.join(timeout)

    # ------------------------------------------------------------------------ the files
    def _paths(self, key: str) -> tuple[Path, Path]:
        """The key's JSON, and the lock every compile into this directory holds: one gcc at a
        time (it takes a core for half a minute), and none for a key another has built."""
        d = self.directory
        return d / f"{key}.json", d / "compile.lock"

    def _library(self, key: str, meta: Path) -> Path | None:
        """The library the key's JSON names, when it is there."""
        if not meta.exists():
            return None
        name = str(json.loads(meta.read_text()).get("library", ""))
        lib = meta.parent / name
        if not (name.startswith(f"{key}-") and name.endswith(".so") and "/" not in name):
            raise ValueError(f"unexpected library name {name!r}")
        return lib if lib.exists() else None

    def _load(
        self,
        key: str,
        desc: dict[str, Any],
        functions: Sequence[ca.Function],
        probe: Sequence[Sequence[Any]],
    ) -> tuple[ca.Function, ...] | None:
        meta, _ = self._paths(key)
        lib: Path | None = None
        try:
            lib = self._library(key, meta)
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

    def _compile(self, key: str, desc: dict[str, Any], recipe: dict[str, Any]) -> None:
        meta, lock = self._paths(key)
        ok = False
        try:
            meta.parent.mkdir(parents=True, exist_ok=True)
            with open(lock, "w") as lk:
                fcntl.flock(lk, fcntl.LOCK_EX)  # another thread or process may be compiling
                if self._library(key, meta) is not None:
                    ok = True  # it did: the next lookup loads and checks it
                    return
                ok = self._build(key, meta, desc, recipe)
        except (OSError, ValueError, json.JSONDecodeError) as exc:
            log.warning("code generation for %s failed: %s", key, exc)
        finally:
            with self._lock:
                if ok:
                    self._entries.pop(key, None)  # the next lookup loads it
                else:
                    self._entries[key] = _Entry("failed")

    def _build(self, key: str, meta: Path, desc: dict[str, Any], recipe: dict[str, Any]) -> bool:
        cc = compiler()
        if cc is None:
            return False
        d = meta.parent
        for stale in d.glob(".build-*"):  # left by a process that ended mid-compile (the
            shutil.rmtree(stale, ignore_errors=True)  # lock is ours: no one builds there)
        with tempfile.TemporaryDirectory(dir=d, prefix=".build-") as tmp:
            c_file = Path(tmp) / f"auvplan_{key}.c"
            so_tmp = Path(tmp) / "fn.so"
            source = [sys.executable, "-m", "solvers.codegen.source", json.dumps(recipe)]
            if not _run(key, [*source, str(c_file)], _child_env()):
                return False
            if not _run(key, [cc, *CFLAGS, "-o", str(so_tmp), str(c_file)]):
                return False
            digest = hashlib.sha256(so_tmp.read_bytes()).hexdigest()
            lib = d / f"{key}-{digest[:16]}.so"
            meta_tmp = Path(tmp) / "fn.json"
            info = {"description": desc, "library": lib.name, "sha256": digest}
            meta_tmp.write_text(json.dumps(info))
            os.replace(so_tmp, lib)
            os.replace(meta_tmp, meta)
        for old in d.glob(f"{key}-*.so"):  # earlier builds (a process using one keeps it)
            if old != lib:
                old.unlink(missing_ok=True)
        return True

    def _warn_once(self) -> None:
        if not self._warned:
            self._warned = True
            log.info("no C compiler or AUVPLAN_CODEGEN=off: CasADi functions run on the VM")


#: Compiler processes running (ended at exit: a half-built library is never renamed in).
_RUNNING: set[subprocess.Popen[str]] = set()


def _child_env() -> dict[str, str]:
    """The environment of the source generator: this process's import path."""
    path = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
    return {**os.environ, "PYTHONPATH": path}


def _run(key: str, cmd: list[str], env: dict[str, str] | None = None) -> bool:
    """Run a child of the compile in its own process group (ended with it at exit)."""
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # its own group: cc1 ends with gcc (_stop)
    )
    _RUNNING.add(proc)
    try:
        _, err = proc.communicate(timeout=COMPILE_TIMEOUT)
    except subprocess.TimeoutExpired:
        _stop(proc)
        proc.communicate()
        err = "timed out"
    finally:
        _RUNNING.discard(proc)
    if proc.returncode != 0:
        log.warning("code generation for %s failed (%s): %s", key, cmd[0], (err or "")[-2000:])
        return False
    return True


def _stop(proc: subprocess.Popen[str]) -> None:
    """End a compiler and its children (gcc runs cc1, as, ld in its process group)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)


@atexit.register
def _stop_compilers() -> None:
    for proc in list(_RUNNING):
        _stop(proc)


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
