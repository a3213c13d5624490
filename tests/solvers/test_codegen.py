"""The on-disk cache of compiled CasADi functions: its key, that a compiled function gives
the VM's values, that a corrupt or foreign library is rebuilt and never loaded, that
concurrent writers leave one whole library, and the fallback to the VM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from solvers.indirect.codegen import build as cg_build
from solvers.indirect.codegen import cache as cg
from solvers.indirect.codegen import layout as cg_layout
from solvers.indirect.codegen.cache import CompiledCache, describe
from tests.servers import cmdline, stop_builds

needs_cc = pytest.mark.skipif(cg.compiler() is None, reason="no C compiler")


def tiny(power: float = 2.0) -> ca.Function:
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y")
    return ca.Function("tiny", [x, y], [ca.sin(x) * y**power + x[0]])


PROBE = [np.array([0.3, -1.2, 2.0]), np.array(1.7)]


def tiny_set(power: float = 2.0) -> list[ca.Function]:
    """The recipe of :func:`tiny` (run in the source generator's child process)."""
    return [tiny(power)]


def recipe(power: float = 2.0) -> dict[str, object]:
    return {"module": __name__, "function": "tiny_set", "args": [power]}


STRUCTURE = {"kind": "tiny", "n": 3}


@pytest.fixture(autouse=True)
def _codegen_on(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[None]:
    """Code generation on; at the end, the test's builds that still run are stopped (SIGTERM:
    they clean up), also when the test failed."""
    monkeypatch.delenv("AUVPLAN_CODEGEN", raising=False)
    yield
    stop_builds(tmp_path)


def test_key_depends_on_structure_version_and_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    k1, desc = describe(STRUCTURE)
    assert describe(dict(STRUCTURE))[0] == k1  # deterministic
    assert describe({**STRUCTURE, "n": 4})[0] != k1
    assert desc["casadi"] == ca.CasadiMeta.version() and desc["structure"] == STRUCTURE
    monkeypatch.setattr(cg, "CFLAGS", ("-O2", "-shared", "-fPIC"))
    assert describe(STRUCTURE)[0] != k1


@needs_cc
def test_compiled_function_matches_and_is_reused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    f = tiny()
    got = CompiledCache(tmp_path).lookup(STRUCTURE, [f], [PROBE], recipe(), background=False)
    assert got is not None
    np.testing.assert_allclose(np.asarray(got[0](*PROBE)), np.asarray(f(*PROBE)), rtol=1e-14)
    key, _ = describe(STRUCTURE)
    assert (tmp_path / f"{key}.json").exists() and len(list(tmp_path.glob(f"{key}-*.so"))) == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".build-")]

    # a new process (a new cache object) loads it without compiling
    def no_compile(*args: object) -> bool:
        raise AssertionError("compiled again")

    monkeypatch.setattr(cg, "start_build", no_compile)
    again = CompiledCache(tmp_path).lookup(STRUCTURE, [f], [PROBE], recipe())
    assert again is not None
    np.testing.assert_allclose(np.asarray(again[0](*PROBE)), np.asarray(f(*PROBE)), rtol=1e-14)


@needs_cc
def test_background_lookup_answers_none_until_ready(tmp_path: Path) -> None:
    cache, f = CompiledCache(tmp_path), tiny()
    assert cache.lookup(STRUCTURE, [f], [PROBE], recipe()) is None  # the VM serves meanwhile
    cache.wait()
    assert cache.lookup(STRUCTURE, [f], [PROBE], recipe()) is not None


@needs_cc
@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign description"])
def test_corrupt_or_foreign_library_is_rebuilt(tmp_path: Path, damage: str) -> None:
    f = tiny()
    assert CompiledCache(tmp_path).lookup(STRUCTURE, [f], [PROBE], recipe(), background=False)
    key, _ = describe(STRUCTURE)
    (lib,) = tmp_path.glob(f"{key}-*.so")
    meta = tmp_path / f"{key}.json"
    if damage == "garbage":
        lib.write_bytes(b"not a library")
    elif damage == "truncated":
        lib.write_bytes(lib.read_bytes()[:1000])
    else:
        info = json.loads(meta.read_text())
        info["description"]["casadi"] = "0.0.0"
        meta.write_text(json.dumps(info))
    fresh = CompiledCache(tmp_path)
    assert (
        fresh.lookup(STRUCTURE, [f], [PROBE], recipe()) is None
    )  # rejected, rebuilt in background
    fresh.wait()
    got = fresh.lookup(STRUCTURE, [f], [PROBE], recipe())
    assert got is not None
    np.testing.assert_allclose(np.asarray(got[0](*PROBE)), np.asarray(f(*PROBE)), rtol=1e-14)


@needs_cc
def test_library_with_other_values_is_not_trusted(tmp_path: Path) -> None:
    """A whole, well-signed library of another formula under the key (e.g. the formulas
    changed and the key did not) fails the check of its values and is rebuilt."""
    assert CompiledCache(tmp_path).lookup(
        STRUCTURE, [tiny(2.0)], [PROBE], recipe(2.0), background=False
    )
    f3 = tiny(3.0)
    got = CompiledCache(tmp_path).lookup(STRUCTURE, [f3], [PROBE], recipe(3.0), background=False)
    assert got is not None
    np.testing.assert_allclose(np.asarray(got[0](*PROBE)), np.asarray(f3(*PROBE)), rtol=1e-14)


@needs_cc
def test_concurrent_writers_leave_one_whole_library(tmp_path: Path) -> None:
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parents[2])!r})
        from pathlib import Path
        import numpy as np
        from tests.solvers.test_codegen import PROBE, STRUCTURE, recipe, tiny
        from solvers.indirect.codegen.cache import CompiledCache
        got = CompiledCache(Path({str(tmp_path)!r})).lookup(
            STRUCTURE, [tiny()], [PROBE], recipe(), background=False)
        assert got is not None
        print(float(np.asarray(got[0](*PROBE))[0, 0]))
        """
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
        for _ in range(3)
    ]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    want = float(np.asarray(tiny()(*PROBE))[0, 0])
    assert all(float(o.strip()) == pytest.approx(want, rel=1e-14) for o in outs)
    names = sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".log"))
    key, _ = describe(STRUCTURE)
    info = json.loads((tmp_path / f"{key}.json").read_text())
    assert names == sorted([f"{key}.json", f"{key}.lock", "slot-0.lock", info["library"]])


def test_off_or_without_compiler_stays_on_the_vm(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("AUVPLAN_CODEGEN", "off")
    assert (
        CompiledCache(tmp_path).lookup(STRUCTURE, [tiny()], [PROBE], recipe(), background=False)
        is None
    )
    monkeypatch.delenv("AUVPLAN_CODEGEN")
    monkeypatch.setattr(cg, "compiler", lambda: None)
    assert (
        CompiledCache(tmp_path).lookup(STRUCTURE, [tiny()], [PROBE], recipe(), background=False)
        is None
    )
    assert list(tmp_path.iterdir()) == []


@needs_cc
def test_a_cached_library_loads_without_a_compiler_but_not_when_switched_off(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As in the service's image: compiled at build time, loaded where no compiler is."""
    f = tiny()
    assert CompiledCache(tmp_path).lookup(STRUCTURE, [f], [PROBE], recipe(), background=False)
    monkeypatch.setattr(cg, "compiler", lambda: None)
    got = CompiledCache(tmp_path).lookup(STRUCTURE, [f], [PROBE], recipe())
    assert got is not None
    np.testing.assert_allclose(np.asarray(got[0](*PROBE)), np.asarray(f(*PROBE)), rtol=1e-14)
    # another structure, not in the cache: the VM, and nothing is written
    before = sorted(p.name for p in tmp_path.iterdir())
    other = {**STRUCTURE, "n": 5}
    assert CompiledCache(tmp_path).lookup(other, [f], [PROBE], recipe(), background=False) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    monkeypatch.setenv("AUVPLAN_CODEGEN", "off")
    assert CompiledCache(tmp_path).lookup(STRUCTURE, [f], [PROBE], recipe()) is None


def test_failing_compiler_stays_on_the_vm(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "/bin/false")  # the build process's compiler
    cache = CompiledCache(tmp_path)
    assert cache.lookup(STRUCTURE, [tiny()], [PROBE], recipe(), background=False) is None
    assert (
        cache.lookup(STRUCTURE, [tiny()], [PROBE], recipe()) is None
    )  # not retried in this process
    key, _ = describe(STRUCTURE)
    assert not list(tmp_path.glob(f"{key}*.so"))


# ---------------------------------------------------------------------------- the builds
SLOW_CC = """#!/bin/sh
# a compiler that never ends: a child (as gcc runs cc1) naming the build's files
"{python}" -c "import time; time.sleep(600)" "$@" &
wait
"""


def _slow_cc(tmp_path: Path) -> Path:
    cc = tmp_path / "slow-cc"
    cc.write_text(SLOW_CC.format(python=sys.executable))
    cc.chmod(0o755)
    return cc


def _using(directory: Path) -> list[int]:
    return cg_build._processes_using(directory)


def _compiling(layout: cg_layout.Layout, key: str) -> bool:
    """The slow compiler's child runs in the key's build directory."""
    dirs = layout.build_dirs(key)
    return bool(dirs) and any("sleep(600)" in cmdline(p) for p in _using(dirs[0]))


def _wait_until(cond: Callable[[], bool], timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


@dataclass
class SlowBuild:
    """A cache whose build of STRUCTURE is in its compile, which never ends by itself."""

    cache: CompiledCache
    key: str
    layout: cg_layout.Layout
    proc: subprocess.Popen[bytes]


def _slow_build(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> SlowBuild:
    monkeypatch.setenv("CC", str(_slow_cc(tmp_path)))
    cache = CompiledCache(tmp_path / "codegen")
    assert cache.lookup(STRUCTURE, [tiny()], [PROBE], recipe()) is None
    key, _ = describe(STRUCTURE)
    _wait_until(lambda: _compiling(cache.layout, key))
    proc = cache._entries[key].build
    assert proc is not None
    return SlowBuild(cache, key, cache.layout, proc)


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGINT])
def test_a_stopped_build_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, how: signal.Signals
) -> None:
    slow = _slow_build(tmp_path, monkeypatch)
    key, layout, proc = slow.key, slow.layout, slow.proc
    (build_dir,) = layout.build_dirs(key)
    assert layout.building(key)
    assert layout.status(key).exists() and "compiling" in layout.status(key).read_text()
    proc.send_signal(how)
    assert proc.wait(timeout=30) == 143
    _wait_until(lambda: not _using(build_dir), timeout=10)
    assert not build_dir.exists() and not layout.building(key)
    assert not layout.status(key).exists() and not list(layout.dir.glob("*.so"))
    assert [e["state"] for e in layout.report()] == ["requested"]


def test_a_dead_builds_compilers_are_ended_and_its_directory_removed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A build killed with SIGKILL cannot clean up: the next build of its key (the key's lock
    free proves the owner gone) ends the compiler still writing there and removes its
    directory, then builds; a build directory of a key whose build runs is left alone."""
    slow = _slow_build(tmp_path, monkeypatch)
    key, layout, proc = slow.key, slow.layout, slow.proc
    (stale,) = layout.build_dirs(key)
    # another key's live build directory (its lock held here): never touched
    other = layout.dir / f".build-{'f' * 32}-live"
    other.mkdir()
    with cg_layout.exclusive(layout.lock("f" * 32), wait=True):
        proc.kill()
        proc.wait()
        # gcc would die with its build (PR_SET_PDEATHSIG); its child goes on writing: an orphan
        orphans = _using(stale)
        assert orphans
        monkeypatch.delenv("CC")
        again = CompiledCache(layout.dir)
        got = again.lookup(STRUCTURE, [tiny()], [PROBE], recipe(), background=False)
        assert got is not None
        assert not stale.exists() and other.exists()
    _wait_until(lambda: not any(Path(f"/proc/{p}").exists() for p in orphans), timeout=10)
    assert [e["state"] for e in layout.report()] == ["compiled"]


def test_one_build_per_key_and_a_bounded_number_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Many processes ask for two keys at once: one build per key runs, one compile at a
    time (AUVPLAN_MAX_COMPILES=1), the other queued; both land."""
    monkeypatch.setenv("CC", str(_slow_cc(tmp_path)))
    structures = [STRUCTURE, {**STRUCTURE, "n": 7}]
    caches = [CompiledCache(tmp_path) for _ in range(4)]
    for c in caches:
        for st in structures:
            assert c.lookup(st, [tiny()], [PROBE], recipe()) is None
    layout = caches[0].layout
    keys = [describe(st)[0] for st in structures]
    _wait_until(lambda: sorted(e["state"] for e in layout.report()) == ["compiling", "queued"])
    time.sleep(1.0)
    states = sorted(e["state"] for e in layout.report())
    assert states == ["compiling", "queued"]
    assert sum(len(layout.build_dirs(k)) for k in keys) == 1
    builders = [p for c in caches for e in c._entries.values() if (p := e.build) is not None]
    _wait_until(lambda: sum(p.poll() is None for p in builders) == 2)  # the duplicates leave
    assert all(p.returncode == 0 for p in builders if p.poll() is not None)
    alive = [p for p in builders if p.poll() is None]
    for p in alive:
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=30)
    assert not list(layout.dir.glob(".build-*"))


def test_a_stopped_build_of_another_process_is_taken_over(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Process A asks while B's build runs (A's own build leaves it to B's); B's build is
    stopped with SIGTERM: A's next look starts a build of its own, which lands."""
    b = _slow_build(tmp_path, monkeypatch)
    layout, b_build = b.layout, b.proc
    a = CompiledCache(layout.dir)
    assert a.lookup(STRUCTURE, [tiny()], [PROBE], recipe()) is None  # B's runs: A waits
    monkeypatch.delenv("CC")  # A's own build, when it comes, compiles for real
    b_build.send_signal(signal.SIGTERM)
    assert b_build.wait(timeout=30) == 143
    deadline = time.monotonic() + 120
    got = None
    while got is None and time.monotonic() < deadline:
        got = a.lookup(STRUCTURE, [tiny()], [PROBE], recipe())
        time.sleep(0.2)
    assert got is not None, layout.report()
    np.testing.assert_allclose(np.asarray(got[0](*PROBE)), np.asarray(tiny()(*PROBE)), rtol=1e-14)
