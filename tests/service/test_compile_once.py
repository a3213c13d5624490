"""Compiles on a fresh machine, with real servers, real processes and a real gcc: restarts and
crashes of the server never orphan or repeat a compile, two servers on one cache directory
share one compile, and a build stopped with SIGTERM leaves nothing behind.

A watcher samples every process of the machine (``/proc``) while the servers come and go and
records, for every compiler process (gcc, cc1, as, ld, the source generator) working in a
build directory of the test's cache: its key, its build directory, and whether the build
process that will install its result (an ancestor running ``solvers.indirect.codegen build``) is
alive. Without a C compiler the tests check the VM path instead (and say so in their skip reason).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from solvers.indirect.codegen.build import compiler
from tests.servers import BUILD_COMMAND, Server, builds_in, cmdline, parent, pids, stop_builds

#: The structure the warm-up compiles: the shooting functions of one obstacle (case 1).
WARM_ONE = {"AUVPLAN_PREBUILD_OBSTACLES": "[1]"}
#: Seconds a compile may take here: gcc -O1 on ~4 MB of C, niced, beside the tests' servers.
COMPILE_LIMIT = 420.0
#: Seconds from a server's start to its warm-up asking for the library (imports, a first plan).
START_SLACK = 45.0
BUILD_DIR = re.compile(r"\.build-([0-9a-f]{32})-[^/\s\x00]+")


@dataclass
class Watch:
    """What the watcher saw (see the module)."""

    cache: Path
    build_dirs: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))
    max_dirs_at_once: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    orphans: list[str] = field(default_factory=list)
    compilers_seen: set[tuple[int, str]] = field(default_factory=set)
    samples: int = 0

    def sample(self) -> None:
        now: dict[str, set[str]] = defaultdict(set)
        for pid in pids():
            cmd = cmdline(pid)
            if str(self.cache) not in cmd or BUILD_COMMAND in cmd:
                continue
            m = BUILD_DIR.search(cmd)
            if m is None:
                continue
            key, where = m.group(1), m.group(0)
            now[key].add(where)
            self.build_dirs[key].add(where)
            self.compilers_seen.add((pid, cmd.split(" ", 1)[0].rsplit("/", 1)[-1]))
            if not self._has_builder(pid, key):
                self.orphans.append(f"{pid} {cmd[:160]}")
        for key, dirs in now.items():
            self.max_dirs_at_once[key] = max(self.max_dirs_at_once[key], len(dirs))
        self.samples += 1

    @staticmethod
    def _has_builder(pid: int, key: str) -> bool:
        """Whether an ancestor of ``pid`` is the live build of ``key``."""
        for _ in range(20):
            pid = parent(pid)
            if pid <= 1:
                return False
            cmd = cmdline(pid)
            if BUILD_COMMAND in cmd and key in cmd:
                return True
        return False


@contextlib.contextmanager
def watching(cache: Path) -> Iterator[Watch]:
    watch, stop = Watch(cache), threading.Event()

    def loop() -> None:
        while not stop.is_set():
            watch.sample()
            time.sleep(0.02)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield watch
    finally:
        stop.set()
        thread.join()


def _libraries(cache: Path) -> list[Path]:
    return sorted((cache / "codegen").glob("*.so"))


def _server(tmp: Path, name: str, cache: Path) -> Server:
    return Server(
        tmp / name,
        tmp / f"{name}.log",
        AUVPLAN_CODEGEN="on",
        AUVPLAN_CACHE_DIR=str(cache),
        AUVPLAN_WARM_UP="1",
        **WARM_ONE,
    )


def _crash(server: Server) -> None:
    """SIGKILL the server and its worker processes, as an out-of-memory kill or a container
    stop would (the builds it started are in sessions of their own)."""
    for pid in server.kill():
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _indirect_codegen(url: str) -> bool:
    body = {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 10, "y": 10},
        "horizon": 10.0,
        "obstacles": [{"x": "2.1*t", "y": "11 - 2.1*t", "clearance": 4.0}],
        "method": "indirect",
        "options": {"samples": 11},
    }
    r = httpx.post(url + "/plan", json=body, timeout=120)
    assert r.status_code == 200, r.text
    return bool(r.json()["solver"]["codegen"])


def _await_compiled(url: str, limit: float) -> float:
    """Seconds until a case-1 plan's indirect method ran compiled (asserts within limit)."""
    t0 = time.monotonic()
    while not _indirect_codegen(url):
        assert time.monotonic() - t0 < limit, httpx.get(url + "/health").json()["codegen"]
        time.sleep(2)
    return time.monotonic() - t0


@pytest.mark.skipif(compiler() is None, reason="no C compiler: see test_without_a_compiler")
def test_restarts_and_crashes_never_orphan_or_repeat_a_compile(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    t_first, wall_first = time.monotonic(), time.time()
    try:
        with watching(cache) as watch:
            for how in ("SIGTERM", "SIGKILL", "SIGTERM"):
                server = _server(tmp_path, f"s-{how}-{time.monotonic_ns()}", cache).start()
                time.sleep(2)
                if how == "SIGTERM":
                    server.stop()
                else:
                    _crash(server)
            server = _server(tmp_path, "last", cache).start()
            try:
                waited = _await_compiled(server.url, COMPILE_LIMIT)
                health = httpx.get(server.url + "/health").json()["codegen"]
            finally:
                server.stop()
        took = time.monotonic() - t_first
    finally:
        stop_builds(cache)
    (meta,) = [m for m in (cache / "codegen").glob("*.json") if "." not in m.stem]
    info = json.loads(meta.read_text())
    landed = meta.stat().st_mtime - wall_first
    print(
        f"first start to a compiled case-1 answer: {took:.0f} s (last server {waited:.0f} s); "
        f"the library landed {landed:.0f} s after the first start, its compile took "
        f"{info['compile_seconds']:.0f} s"
    )
    print(f"compiler processes seen: {sorted(watch.compilers_seen)}")
    assert watch.samples > 100
    assert watch.compilers_seen, "no compile was seen"
    assert not watch.orphans, watch.orphans
    assert all(n == 1 for n in watch.max_dirs_at_once.values()), watch.max_dirs_at_once
    # one compile of the key over four servers: the first one's, never restarted
    assert all(len(d) == 1 for d in watch.build_dirs.values()), watch.build_dirs
    assert [s["state"] for s in health["structures"]] == ["compiled"], health
    assert len(_libraries(cache)) == 1
    assert not list((cache / "codegen").glob(".build-*"))
    # within one compile time after the first start (the first server's warm-up asked for it
    # within seconds; the restarts neither delayed nor repeated it)
    assert landed <= info["compile_seconds"] + START_SLACK, (landed, info)


@pytest.mark.skipif(compiler() is None, reason="no C compiler: see test_without_a_compiler")
def test_two_servers_on_one_cache_share_one_compile(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    servers = [_server(tmp_path, name, cache) for name in ("a", "b")]
    try:
        with watching(cache) as watch:
            starts = [threading.Thread(target=s.start) for s in servers]
            for th in starts:
                th.start()
            for th in starts:
                th.join()
            for s in servers:
                assert s.url and s.proc is not None and s.proc.poll() is None
            for s in servers:  # both load the one library
                _await_compiled(s.url, COMPILE_LIMIT)
    finally:
        for s in servers:
            s.stop()
        stop_builds(cache)
    assert not watch.orphans, watch.orphans
    assert all(len(d) == 1 for d in watch.build_dirs.values()), watch.build_dirs
    assert len(watch.build_dirs) == 1, watch.build_dirs  # the one structure warmed up
    assert len(_libraries(cache)) == 1


@pytest.mark.skipif(compiler() is not None, reason="a C compiler is here: the tests above")
def test_without_a_compiler(tmp_path: Path) -> None:
    """No compiler on this machine: the VM serves, nothing is built, /health says so."""
    cache = tmp_path / "cache"
    server = _server(tmp_path, "vm", cache).start()
    try:
        assert _indirect_codegen(server.url) is False
        health = httpx.get(server.url + "/health").json()["codegen"]
    finally:
        server.stop()
    assert health["compiler"] is False and health["structures"] == []
    assert not builds_in(cache) and not _libraries(cache)
