"""A uvicorn of the service in a subprocess, on its own port and data directory, for tests
that need a real server (the suite's shared one, and servers tests kill or configure)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pids() -> list[int]:
    """Every process of the machine (Linux ``/proc``)."""
    return [int(e.name) for e in Path("/proc").iterdir() if e.name.isdigit()]


def cmdline(pid: int) -> str:
    """A process's command line, its arguments joined by spaces ("" once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\x00", b" ").decode()
    except OSError:
        return ""


def parent(pid: int) -> int:
    """A process's parent pid (0 once it is gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return 0
    return int(stat.rsplit(")", 1)[1].split()[1])


def children_of(pid: int) -> list[int]:
    return [child for child in pids() if parent(child) == pid]


#: What the command line of a compiled-functions build holds (solvers.indirect.codegen.build).
BUILD_COMMAND = "solvers.indirect.codegen build"


def builds_in(directory: Path) -> list[int]:
    """The running compiled-functions builds whose command line names ``directory``."""
    return [p for p in pids() if BUILD_COMMAND in (c := cmdline(p)) and str(directory) in c]


def stop_builds(directory: Path, timeout: float = 30) -> None:
    """SIGTERM the builds naming ``directory`` and wait for them to end (they clean up): a
    compile a test started is the test's to end."""
    mine = builds_in(directory)
    for pid in mine:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout
    while any(Path(f"/proc/{p}").exists() for p in mine) and time.monotonic() < deadline:
        time.sleep(0.05)


class Server:
    """A uvicorn of the service on its own port and data directory."""

    def __init__(self, data_dir: Path, log: Path, **env: str) -> None:
        self.data_dir = data_dir
        self.log_path = log
        self.env = {
            **os.environ,
            "AUVPLAN_WORKERS": "1",
            "AUVPLAN_QUEUE_SIZE": "1",
            "AUVPLAN_WARM_UP": "0",
            "AUVPLAN_DATA_DIR": str(data_dir),
            "PYTHONUNBUFFERED": "1",
            **env,
        }
        self.proc: subprocess.Popen[bytes] | None = None
        self.url = ""

    def start(self, timeout: float = 120) -> Server:
        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        with open(self.log_path, "a") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "service.main:app", "--port", str(port)],
                cwd=ROOT,
                env=self.env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        deadline = time.monotonic() + timeout
        while True:
            assert self.proc.poll() is None, self.log_path.read_text()[-3000:]
            try:
                if httpx.get(self.url + "/health", timeout=2).json()["status"] == "ok":
                    return self
            except (httpx.HTTPError, ValueError):
                pass
            assert time.monotonic() < deadline, "server did not start"
            time.sleep(0.1)

    def kill(self) -> list[int]:
        """SIGKILL the server, as a crash would; its child processes (pids returned) stay."""
        assert self.proc is not None
        children = children_of(self.proc.pid)
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        return children

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
