"""A throw-away PostgreSQL server for the history tests: Debian's ``postgresql``
binaries (``/usr/lib/postgresql/*/bin``), a cluster made by ``initdb`` in a temporary
folder, ``pg_ctl`` on a free loopback port with password (scram) authentication,
stopped and removed after. PostgreSQL refuses to run as root: as root the server
runs as the ``postgres`` user the package creates (``runuser``)."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

USER, PASSWORD, DB = "dpc", "dpc-test-pw", "dpc"


def pg_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


def why_not() -> str | None:
    """Why no server can be started here (None: it can)."""
    if pg_bin() is None:
        return (
            "PostgreSQL is not installed (Debian package postgresql: scripts/test.sh installs it)"
        )
    if os.geteuid() == 0 and (shutil.which("runuser") is None or _uid("postgres") is None):
        return "running as root without a 'postgres' user to run the server as"
    return None


def _uid(name: str) -> int | None:
    import pwd

    try:
        return pwd.getpwnam(name).pw_uid
    except KeyError:
        return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class PgServer:
    root: Path
    port: int
    bindir: Path

    def url(self, password: str = PASSWORD) -> str:
        return f"postgresql://{USER}:{password}@127.0.0.1:{self.port}/{DB}"

    def _run(self, *cmd: str) -> subprocess.CompletedProcess:
        argv = [str(self.bindir / cmd[0]), *cmd[1:]]
        if os.geteuid() == 0:
            argv = ["runuser", "-u", "postgres", "--", *argv]
        return subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)

    def stop(self) -> None:
        self._run("pg_ctl", "-D", str(self.root / "data"), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.root, ignore_errors=True)


def start() -> PgServer:
    bindir = pg_bin()
    assert bindir is not None
    root = Path(tempfile.mkdtemp(prefix="dpc-pg-"))
    os.chmod(root, 0o755)
    pw = root / "pw"
    pw.write_text(PASSWORD + "\n")
    if os.geteuid() == 0:
        uid = _uid("postgres")
        assert uid is not None
        os.chown(root, uid, -1)
        os.chown(pw, uid, -1)
    server = PgServer(root, free_port(), bindir)
    r = server._run(
        "initdb", "-D", str(root / "data"), "-U", USER, f"--pwfile={pw}",
        "--auth=scram-sha-256", "-E", "UTF8", "--no-sync",
    )  # fmt: skip
    if r.returncode:
        raise RuntimeError(f"initdb failed: {r.stderr or r.stdout}")
    opts = f"-c listen_addresses=127.0.0.1 -p {server.port} -k {root} -c fsync=off"
    r = server._run(
        "pg_ctl", "-D", str(root / "data"), "-o", opts, "-l", str(root / "log"), "-w", "start"
    )
    if r.returncode:
        log = (root / "log").read_text() if (root / "log").exists() else ""
        raise RuntimeError(f"pg_ctl start failed: {r.stderr or r.stdout}\n{log}")
    env = {**os.environ, "PGPASSWORD": PASSWORD}  # the client needs no other user
    argv = [str(bindir / "createdb"), "-h", "127.0.0.1", "-p", str(server.port), "-U", USER, DB]
    r = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=60, check=False)
    if r.returncode:
        server.stop()
        raise RuntimeError(f"createdb failed: {r.stderr}")
    return server
