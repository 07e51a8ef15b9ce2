"""A real MLflow tracking server for the tracking tests: `mlflow server` on a SQLite backend and a
local artifact folder, on 127.0.0.1 at a free port, one for the session (it takes ~30 s to answer
on a loaded machine). It runs as its own process group (uvicorn workers and job consumers of its
own), and the whole group is ended afterwards."""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.conftest import missing
from tests.reports.test_browser import chromium  # noqa: F401 — the browser test's fixture
from tests.tuning.conftest import made_names, write_study  # noqa: F401 — small study files

START_TIMEOUT = 180.0


@dataclasses.dataclass
class Server:
    uri: str
    db: Path
    """The backend store: `sqlite:///{db}` reaches the runs without the server."""
    process: subprocess.Popen

    def kill(self) -> None:
        """End the server's whole process group at once (a crash, as far as clients see)."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait(timeout=30)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def healthy(uri: str) -> bool:
    try:
        with urllib.request.urlopen(f"{uri}/health", timeout=2) as answer:
            return answer.status == 200
    except OSError:
        return False


@pytest.fixture(scope="session")
def booting_server(tmp_path_factory) -> Server:
    """The server, started and not yet waited for (`mlflow_server` waits): a test can prepare
    meanwhile."""
    try:
        import mlflow  # noqa: F401
    except ImportError:
        missing("mlflow", "pip install -e '.[mlflow]'")
    folder = tmp_path_factory.mktemp("mlflow")
    port = free_port()
    db = folder / "m.db"
    program = Path(sys.executable).parent / "mlflow"
    log = open(folder / "server.log", "wb")  # noqa: SIM115 — the server writes it while it runs
    process = subprocess.Popen(
        [str(program), "server", "--backend-store-uri", f"sqlite:///{db}",
         "--default-artifact-root", str(folder / "art"), "--host", "127.0.0.1", "--port",
         str(port), "--workers", "1"],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True, cwd=folder,
        env={**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"})  # no job consumers
    server = Server(f"http://127.0.0.1:{port}", db, process)
    yield server
    try:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=10)
    except ProcessLookupError:
        pass
    except subprocess.TimeoutExpired:
        server.kill()
    log.close()


@pytest.fixture(scope="session")
def mlflow_server(booting_server: Server) -> Server:
    """The server, answering `/health`."""
    deadline = time.monotonic() + START_TIMEOUT
    while not healthy(booting_server.uri):
        if booting_server.process.poll() is not None or time.monotonic() > deadline:
            booting_server.kill()
            log_text = (booting_server.db.parent / "server.log").read_text()[-2000:]
            pytest.fail(f"mlflow server did not start: {log_text}")
        time.sleep(0.5)
    return booting_server
