"""The service in a uvicorn subprocess for the benchmarks (bench/run.py, bench/load.py): its own
free loopback port and data directory, the project's venv when there is one."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@contextlib.contextmanager
def checkout(rev: str) -> Iterator[Path]:
    """Revision ``rev`` of this repository in a temporary git worktree (removed after)."""
    with tempfile.TemporaryDirectory(prefix="auvplan-baseline-") as tmp:
        base = Path(tmp) / "baseline"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(base), rev],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        try:
            yield base
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


_QUIET = ("--log-level", "warning")


@contextlib.contextmanager
def server(
    workers: int, port: int | None = None, root: Path = ROOT, **env_extra: str
) -> Iterator[str]:
    """A uvicorn subprocess with ``workers`` solver workers (and any other AUVPLAN_ or
    environment variables given) on ``port`` (default: a free one), running the code of the
    checkout at ``root`` (default: this one) with this venv's packages; yields its base URL
    once /health says ok. Stopped (its process group) on exit."""
    import httpx

    python = ROOT / ".venv" / "bin" / "python"
    exe = str(python) if python.exists() else sys.executable
    port = port or free_port()
    with tempfile.TemporaryDirectory(prefix="auvplan-bench-") as tmp:
        env = dict(os.environ)
        env.update(
            {"AUVPLAN_WORKERS": str(workers), "AUVPLAN_PORT": str(port), "AUVPLAN_DATA_DIR": tmp}
        )
        if root != ROOT:
            env["PYTHONPATH"] = str(root)
        env.update(env_extra)
        errlog = Path(tmp) / "server.log"
        with errlog.open("w") as err:
            proc = subprocess.Popen(
                [exe, "-m", "uvicorn", "service.main:app", "--port", str(port), *_QUIET],
                cwd=root,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=err,
                start_new_session=True,
            )
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 180
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"uvicorn exited: {errlog.read_text()[-2000:]}")
                with contextlib.suppress(httpx.HTTPError):
                    r = httpx.get(url + "/health", timeout=2)
                    if r.status_code == 200 and r.json().get("status") == "ok":
                        break
                if time.monotonic() > deadline:
                    raise RuntimeError("uvicorn did not become healthy in 180 s")
                time.sleep(0.2)
            yield url
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, 15)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, 9)
                proc.wait()
