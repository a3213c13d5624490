"""A throw-away PostgreSQL cluster for tests: ``initdb`` into a temporary directory, a free
TCP port on loopback, its unix socket in that directory, ``pg_ctl stop`` at the end.

PostgreSQL refuses to run as root: as root the cluster belongs to the ``postgres`` user (the
one Debian's package creates), or to ``nobody``. Where the server binaries are not installed,
:func:`binaries` is None and the tests that need a server skip with that reason.
"""

from __future__ import annotations

import os
import pwd
import shutil
import subprocess
import tempfile
import uuid
from pathlib import Path

from tests.servers import free_port

#: Where Debian puts the server binaries (they are not on PATH there by default).
DEBIAN_BIN = Path("/usr/lib/postgresql")


def binaries() -> Path | None:
    """The directory of ``initdb`` and ``pg_ctl``, or None when the server is not installed."""
    found = shutil.which("initdb")
    if found:
        return Path(found).parent
    versions = sorted(DEBIAN_BIN.glob("*/bin/initdb"), reverse=True)
    return versions[0].parent if versions else None


def _run_as() -> str | None:
    """The user the cluster runs as when we are root (None: ourselves)."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        try:
            pwd.getpwnam(name)
            return name
        except KeyError:
            continue
    raise RuntimeError("running as root and no 'postgres' or 'nobody' user to run PostgreSQL")


class Postgres:
    """One cluster: :meth:`start`, :meth:`stop` (``pg_ctl stop``, fast), :meth:`destroy`."""

    def __init__(self, bindir: Path) -> None:
        self.bindir = bindir
        self.user = _run_as()
        self.root = Path(tempfile.mkdtemp(prefix="auvplan-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.port = free_port()
        if self.user is not None:
            info = pwd.getpwnam(self.user)
            os.chown(self.root, info.pw_uid, info.pw_gid)
        self._as_owner(
            "initdb", "-D", str(self.data), "-U", "auvplan", "--auth=trust", "-E", "UTF8"
        )

    def _as_owner(self, tool: str, *args: str) -> None:
        command = [str(self.bindir / tool), *args]
        if self.user is not None:
            command = ["runuser", "-u", self.user, "--", *command]
        subprocess.run(command, check=True, capture_output=True, cwd=self.root, timeout=120)

    def start(self) -> Postgres:
        options = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off"
        self._as_owner(
            "pg_ctl", "start", "-w", "-D", str(self.data), "-l", str(self.log), "-o", options
        )
        return self

    def stop(self) -> None:
        self._as_owner("pg_ctl", "stop", "-w", "-m", "fast", "-D", str(self.data))

    def running(self) -> bool:
        return (self.data / "postmaster.pid").exists()

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://auvplan@127.0.0.1:{self.port}/{dbname}"

    def new_database(self) -> str:
        """A fresh, empty database's URL."""
        import psycopg

        name = "t_" + uuid.uuid4().hex[:12]
        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        return self.url(name)

    def destroy(self) -> None:
        if self.running():
            self.stop()
        shutil.rmtree(self.root, ignore_errors=True)
