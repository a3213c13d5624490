"""What a compile running beside the service takes from the requests it serves.

    .venv/bin/python bench/compile_load.py [--seconds 25] [--streams 4]

One uvicorn server (``AUVPLAN_WORKERS=2``, compiled functions off so that every request does
the same work on CasADi's VM) loaded by ``--streams`` clients in a loop, each posting case 1
(``examples/case1.json``, ``method: "collocation"``) on a fresh scenario (the obstacle's
speed changed by 1e-7 m/s per request, so no worker remembers a plan). Five windows of ``--seconds``
each, in this order, in one run:

* ``idle``: no compile;
* ``nice 0``: a real build of the two-obstacle shooting functions (``python -m
  solvers.indirect.codegen build``, gcc -O1 on ~4 MB of C) started at the serving processes'
  priority;
* ``nice 10``: the same build at the service's default ``AUVPLAN_COMPILE_NICE``;
* ``nice 19``: the lowest priority;
* ``idle`` again (the ratios are against the mean of the two idle windows).

Prints, per window, the requests' p50 and p90 latency, their throughput, and the CPU seconds
the build's processes (the source generator, gcc, cc1, as) used in the window, with the ratios
against ``idle``. A script, not a test: nothing here asserts a figure.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import itertools
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402
from serving import server  # noqa: E402

from solvers.indirect.codegen.layout import Layout  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")
#: Request k of the run moves the obstacle at (2.1 + 1e-7 k) t: case 1, never a repeat.
COUNTER = itertools.count()


def load(url: str, seconds: float, streams: int) -> list[float]:
    """Latencies (s) of case-1 requests posted by ``streams`` clients for ``seconds``."""
    body = json.loads((ROOT / "examples" / "case1.json").read_text())
    body["method"] = "collocation"
    out: list[float] = []
    lock = threading.Lock()
    end = time.monotonic() + seconds

    def client(k: int) -> None:
        with httpx.Client(timeout=120) as http:
            while time.monotonic() < end:
                req = copy.deepcopy(body)
                with lock:
                    idx = next(COUNTER)
                req["obstacles"][0]["x"] = f"{2.1 + 1e-7 * idx!r}*t"
                t0 = time.perf_counter()
                r = http.post(url + "/plan", json=req)
                dt = time.perf_counter() - t0
                r.raise_for_status()
                with lock:
                    out.append(dt)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(streams)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return out


def tree_cpu(root: int) -> float:
    """CPU seconds (user + system) of ``root`` and its live descendants, and of the children
    they have waited for."""
    total = 0.0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        pid = int(entry.name)
        if pid != root and not _descends(pid, root):
            continue
        with contextlib.suppress(OSError):
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            total += sum(int(v) for v in fields[11:15]) / TICK  # utime stime cutime cstime
    return total


def _descends(pid: int, root: int) -> bool:
    for _ in range(10):
        try:
            pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except OSError:
            return False
        if pid == root:
            return True
        if pid <= 1:
            return False
    return False


class _Handle:
    def __init__(self, pid: int) -> None:
        self.pid = pid

    def stop(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGTERM)
        while Path(f"/proc/{self.pid}").exists():
            time.sleep(0.1)


def start_build(cache: Path, nice: int) -> _Handle:
    """Ask for the two-obstacle shooting library in ``cache`` (a child process whose lookup
    starts the build detached, at ``nice``) and hand back the build, found by the cache
    directory's own report (its pid once it is queued or compiling)."""
    env = {**os.environ, "AUVPLAN_CACHE_DIR": str(cache), "AUVPLAN_COMPILE_NICE": str(nice)}
    code = "from solvers.indirect.prepare import prebuild\nprebuild([2])\n"
    subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, check=True)
    layout = Layout(cache / "codegen")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        running = [e["pid"] for e in layout.report() if e.get("pid")]
        if running:
            return _Handle(int(running[0]))
        time.sleep(0.1)
    raise RuntimeError("the build did not start")


def window(url: str, name: str, seconds: float, streams: int, build: Any) -> dict:
    time.sleep(3 if build else 0)  # past the source generation, into gcc
    cpu0 = tree_cpu(build.pid) if build else 0.0
    lat = load(url, seconds, streams)
    cpu = (tree_cpu(build.pid) - cpu0) if build else 0.0
    lat.sort()
    return {
        "window": name,
        "requests": len(lat),
        "p50": statistics.median(lat),
        "p90": lat[int(0.9 * (len(lat) - 1))],
        "per_s": len(lat) / seconds,
        "build_cpu_s": cpu,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=25.0)
    ap.add_argument("--streams", type=int, default=4)
    args = ap.parse_args()
    rows = []
    with (
        server(2, AUVPLAN_CODEGEN="off", AUVPLAN_WARM_UP="1") as url,
        tempfile.TemporaryDirectory(prefix="auvplan-compile-load-") as tmp,
    ):
        load(url, 30, args.streams)  # warm both workers (their NLPs of every mesh)
        rows.append(window(url, "idle", args.seconds, args.streams, None))
        for nice in (0, 10, 19):
            build = start_build(Path(tmp) / f"n{nice}", nice)
            try:
                row = window(url, f"nice {nice}", args.seconds, args.streams, build)
            finally:
                build.stop()
            rows.append(row)
        rows.append(window(url, "idle", args.seconds, args.streams, None))
    idle = [r for r in rows if r["window"] == "idle"]
    base = {k: statistics.mean(r[k] for r in idle) for k in ("p50", "per_s")}
    print(
        f"{'window':<8} {'requests':>8} {'p50 s':>7} {'p90 s':>7} {'req/s':>6} {'p50/idle':>8} "
        f"{'req/s / idle':>12} {'build CPU s':>11}"
    )
    for r in rows:
        print(
            f"{r['window']:<8} {r['requests']:>8} {r['p50']:>7.3f} {r['p90']:>7.3f} "
            f"{r['per_s']:>6.2f} {r['p50'] / base['p50']:>8.2f} "
            f"{r['per_s'] / base['per_s']:>12.2f} {r['build_cpu_s']:>11.1f}"
        )
    print(
        f"window {args.seconds:g} s, {args.streams} client streams, 2 workers, "
        f"load average now {os.getloadavg()[0]:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
