"""``python -m solvers.indirect.codegen build [--dir DIR] KEY...``: the one build of each key.

A build is a process of its own, started detached (its own session) by whoever needs the
library, so it outlives a server that stops or a worker that is recycled, and installs its
result itself. For each key, in order:

1. take the key's lock (``<key>.lock``) without waiting -- another build of the key runs: skip
   it -- and hold it to the end, so the lock is free exactly when no build of the key runs;
2. remove what a dead build of the key left (its ``.build-<key>-*`` directory, and any compiler
   still writing there: the lock being ours proves its build is gone);
3. stop if the library is in the cache already;
4. wait for one of the ``AUVPLAN_MAX_COMPILES`` slots (``slot-<i>.lock``);
5. generate the C source in a child (:mod:`solvers.indirect.codegen.source`), compile it with gcc in
its
   own directory (``TMPDIR`` too, so every file of the compile is there), and rename the
   library and then its JSON into the cache.

The build runs niced (``AUVPLAN_COMPILE_NICE``, default +10; its session's autogroup too, see
:func:`lower_priority`) and its compilers end with it:
SIGTERM (or SIGINT, or the timeout) ends the compiler's process group and removes the build
directory; gcc is also asked (``PR_SET_PDEATHSIG``) to die with the build if it is killed.
Exit status: 0 every key built or there already, 1 a build failed, 2 usage.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

from solvers.indirect.codegen.layout import (
    Layout,
    cache_dir,
    compile_nice,
    exclusive,
    key_of,
    max_compiles,
    read_json,
    write_json,
)

log = logging.getLogger("solvers.indirect.codegen.build")

#: gcc flags: -O1 measured 7.5x faster than the VM on the shooting Jacobian, compiled in ~35 s
#: (-O0: 12 s but slower than the VM; -O2/-O3 compile for minutes on 4 MB of generated C).
CFLAGS: tuple[str, ...] = ("-O1", "-shared", "-fPIC")
#: Seconds a compile may take before it is abandoned (the VM goes on serving).
COMPILE_TIMEOUT = 900.0
#: Seconds between looks for a free compile slot.
SLOT_POLL = 0.25
#: Seconds a build tries for its key's lock before it leaves the key to the build holding it
#: (a status probe holds the lock for microseconds).
LOCK_PATIENCE = 1.0


class Stopped(Exception):
    """The build was asked to stop (SIGTERM, SIGINT)."""


def compiler() -> str | None:
    """The C compiler (``$CC`` or gcc or cc on the PATH), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and (path := shutil.which(name)):
            return path
    return None


def main(argv: list[str]) -> int:
    """The command line (see the module)."""
    args = list(argv)
    directory = cache_dir()
    if len(args) >= 2 and args[0] == "--dir":
        directory, args = Path(args[1]), args[2:]
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    signal.signal(signal.SIGTERM, _raise_stopped)
    signal.signal(signal.SIGINT, _raise_stopped)
    lower_priority(compile_nice())
    layout = Layout(directory)
    ok = True
    try:
        for key in args:
            ok = build_key(layout, key) and ok
    except Stopped:
        log.info("stopped: nothing of the build remains")
        return 143
    return 0 if ok else 1


def lower_priority(nice: int) -> None:
    """Run this process and its children ``nice`` steps below the serving processes. With the
    kernel's autogroups (``/proc/sys/kernel/sched_autogroup_enabled``) a niceness only orders
    processes of one session, and a build has a session of its own (it is started detached):
    the session's group is niced too, else it would get an equal share of the CPU."""
    with contextlib.suppress(OSError):
        os.nice(nice)
    with contextlib.suppress(OSError):
        Path("/proc/self/autogroup").write_text(str(nice))


def _raise_stopped(signum: int, frame: FrameType | None) -> None:
    raise Stopped


def build_key(layout: Layout, key: str) -> bool:
    """Build one key's library unless it is there or another build of it runs (True: the
    library is there or on its way)."""
    job = read_json(layout.job(key))
    deadline = time.monotonic() + LOCK_PATIENCE
    while True:
        with exclusive(layout.lock(key), wait=False) as mine:
            if mine:
                return _build_locked(layout, key, job)
        if time.monotonic() >= deadline:
            log.info("%s: another build of this key runs", key)
            return True
        time.sleep(0.05)


def _build_locked(layout: Layout, key: str, job: dict[str, Any] | None) -> bool:
    """Steps 2-5 of the module, the key's lock held."""
    _clear_dead_builds(layout, key)
    try:
        if layout.library(key) is not None:
            return True
    except (ValueError, OSError, json.JSONDecodeError):
        pass  # rebuilt below
    if job is None or key_of(job.get("description", {})) != key:
        log.warning("%s: no valid job description in the cache", key)
        return False
    layout.failed(key).unlink(missing_ok=True)
    write_json(layout.status(key), {"pid": os.getpid(), "stage": "queued", "since": time.time()})
    try:
        with _slot(layout):
            write_json(
                layout.status(key), {"pid": os.getpid(), "stage": "compiling", "since": time.time()}
            )
            reason = _compile(layout, key, job)
    finally:
        layout.status(key).unlink(missing_ok=True)
    if reason is not None:
        write_json(layout.failed(key), {"reason": reason, "at": time.time()})
        log.warning("%s: build failed: %s", key, reason)
        return False
    layout.job(key).unlink(missing_ok=True)
    return True


@contextlib.contextmanager
def _slot(layout: Layout) -> Iterator[int]:
    """Hold one of the compile slots for the block (waiting for one to be free)."""
    while True:
        for i in range(max_compiles()):
            with exclusive(layout.slot(i), wait=False) as mine:
                if mine:
                    yield i
                    return
        time.sleep(SLOT_POLL)


def _compile(layout: Layout, key: str, job: dict[str, Any]) -> str | None:
    """Generate, compile and install the key's library; None, or why it failed."""
    cc = compiler()
    if cc is None:
        return "no C compiler"
    tmp = Path(tempfile.mkdtemp(dir=layout.dir, prefix=f".build-{key}-"))
    started = time.time()
    try:
        c_file = tmp / f"auvplan_{key}.c"
        so_tmp = tmp / "fn.so"
        recipe = json.dumps(job["recipe"])
        env = {**child_env(), "TMPDIR": str(tmp)}
        source = [sys.executable, "-m", "solvers.indirect.codegen.source", recipe, str(c_file)]
        for cmd in (source, [cc, *CFLAGS, "-o", str(so_tmp), str(c_file)]):
            if (why := _run(cmd, env)) is not None:
                return why
        _install(layout, key, job, so_tmp, tmp, started)
        return None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _install(
    layout: Layout, key: str, job: dict[str, Any], so_tmp: Path, tmp: Path, started: float
) -> None:
    """Rename the library, then its JSON, into the cache; remove the key's older libraries.
    The JSON records when the compile began (``started``, Unix s) and how long it took."""
    digest = hashlib.sha256(so_tmp.read_bytes()).hexdigest()
    lib = layout.dir / f"{key}-{digest[:16]}.so"
    info = {
        "description": job["description"],
        "label": job.get("label"),
        "library": lib.name,
        "sha256": digest,
        "started": started,
        "compile_seconds": time.time() - started,
    }
    meta_tmp = tmp / "fn.json"
    meta_tmp.write_text(json.dumps(info))
    os.replace(so_tmp, lib)
    os.replace(meta_tmp, layout.meta(key))
    for old in layout.dir.glob(f"{key}-*.so"):  # earlier builds (a process using one keeps it)
        if old != lib:
            old.unlink(missing_ok=True)


def child_env() -> dict[str, str]:
    """The environment of a child that imports the project (the build, the source generator):
    this process's import path."""
    path = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
    return {**os.environ, "PYTHONPATH": path}


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL when the build process dies (Linux)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _run(cmd: list[str], env: dict[str, str]) -> str | None:
    """Run one step in its own process group, ended with the build; None or why it failed."""
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        process_group=0,  # its own group (gcc's cc1, as and ld end with it), in the build's
        # session: the build's (niced) autogroup
        preexec_fn=_die_with_parent,
    )
    try:
        _, err = proc.communicate(timeout=COMPILE_TIMEOUT)
    except subprocess.TimeoutExpired:
        _end_group(proc)
        return f"{Path(cmd[0]).name} timed out after {COMPILE_TIMEOUT:g} s"
    except BaseException:  # Stopped: the group ends with the build
        _end_group(proc)
        raise
    if proc.returncode != 0:
        return f"{Path(cmd[0]).name} exited {proc.returncode}: {(err or '')[-2000:]}"
    return None


def _end_group(proc: subprocess.Popen[str]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _clear_dead_builds(layout: Layout, key: str) -> None:
    """Remove the build directories of the key's dead builds (the key's lock is ours, so
    their builds are gone), first ending any compiler still writing into one."""
    for stale in layout.build_dirs(key):
        for pid in _processes_using(stale):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(stale, ignore_errors=True)


def _processes_using(directory: Path) -> list[int]:
    """Processes whose command line names a file in ``directory`` (Linux ``/proc``)."""
    needle = str(directory).encode()
    out: list[int] = []
    proc = Path("/proc")
    if not proc.is_dir():
        return out
    for entry in proc.iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if needle in cmdline:
            out.append(int(entry.name))
    return out
