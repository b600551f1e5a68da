"""``label --scheduler`` against a real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1.

Each test starts its own cluster as subprocesses (bounded in time, ended by pid); the labels of a faulty
run are compared byte for byte with those of a local run, and the dataset's files with their hashes before.
"""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import mucaslam
from label_frames import write_dataset
from mucaslam.core.errors import LabelError
from mucaslam.labels import LabelConfig
from mucaslam.labels.stage import LabelRun, run

pytest.importorskip("distributed", reason="dask extra not installed")
DASK = Path(sys.executable).with_name("dask")
START_S = 180.0  # bound on starting the cluster


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def stop(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)


def _env() -> dict[str, str]:
    src = str(Path(mucaslam.__file__).resolve().parent.parent)  # this checkout's package, in the workers too
    tests = str(Path(__file__).resolve().parent.parent)
    return {**os.environ, "PYTHONPATH": os.pathsep.join([src, tests]), "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}


def _wait_for_workers(scheduler: subprocess.Popen[bytes], port: int, n: int) -> None:
    """Until the scheduler listens (importing Dask takes tens of seconds on a loaded machine) and has ``n`` workers."""
    import distributed

    deadline = time.monotonic() + START_S
    while True:
        if scheduler.poll() is not None:
            raise RuntimeError(f"dask scheduler exited with {scheduler.returncode}; see cluster.log")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    with distributed.Client(f"tcp://127.0.0.1:{port}", timeout="60s") as client:
        client.wait_for_workers(n, timeout=max(1.0, deadline - time.monotonic()))


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    if not DASK.is_file():
        pytest.skip("the dask CLI is not installed (extra 'dask')")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "cluster.log", "wb")  # noqa: SIM115 - closed when the processes are gone
    scheduler = subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], env=_env(), stdout=log, stderr=log)
    found = Cluster(address, scheduler)
    try:
        for _ in range(2):
            found.workers.append(subprocess.Popen(
                [str(DASK), "worker", address, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1",
                 "--no-nanny", "--no-dashboard"], env=_env(), stdout=log, stderr=log))
        _wait_for_workers(scheduler, port, 2)
        yield found
    finally:
        found.stop()
        log.close()


def _hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _without_runtime(parquet: bytes) -> bytes:
    """The file rewritten without the runtime fields of its recorded config (where it ran: ``scheduler``,
    ``workers``); every row, column and result-changing setting stays, so equal bytes mean equal labels."""
    import io
    import json

    import pyarrow.parquet as pq

    from mucaslam.labels.orb import RUNTIME_FIELDS
    from mucaslam.labels.table import CONFIG_KEY

    table = pq.read_table(io.BytesIO(parquet))
    meta = dict(table.schema.metadata or {})
    config = {k: v for k, v in json.loads(meta[CONFIG_KEY]).items() if k not in RUNTIME_FIELDS}
    meta[CONFIG_KEY] = json.dumps(config, sort_keys=True).encode()
    sink = io.BytesIO()
    pq.write_table(table.replace_schema_metadata(meta), sink)
    return sink.getvalue()


CFG = LabelConfig(workers=1, chunk_frames=3, n_features=2000, progress=False)


@pytest.fixture(scope="module")
def dataset_and_local(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes]:
    root = write_dataset(tmp_path_factory.mktemp("data") / "ds", frames=45)
    local = run(LabelRun(dataset=root, out=tmp_path_factory.mktemp("local") / "labels.parquet", labels=CFG))
    return root, local.read_bytes()


def _when_parts(out: Path, at_least: int, action: object, timeout_s: float = 120.0) -> threading.Thread:
    """Call ``action()`` once ``<out>.parts/`` holds ``at_least`` finished chunks (a background thread)."""
    def watch() -> None:
        parts = out.with_name(out.name + ".parts")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if parts.is_dir() and sum(1 for p in parts.iterdir() if not p.name.startswith(".")) >= at_least:
                action()  # type: ignore[operator]
                return
            time.sleep(0.01)
    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_kill_9_of_a_worker_mid_run_still_gives_the_local_labels(
        cluster: Cluster, dataset_and_local: tuple[Path, bytes], tmp_path: Path) -> None:
    root, local = dataset_and_local
    before = _hashes(root)
    out = tmp_path / "labels.parquet"
    victim = cluster.workers[0]
    watcher = _when_parts(out, 2, lambda: os.kill(victim.pid, signal.SIGKILL))
    labels = run(LabelRun(dataset=root, out=out, labels=CFG.__class__(**{**CFG.__dict__,
                                                                          "scheduler": cluster.address})))
    watcher.join(timeout=5)
    assert victim.poll() is not None, "the worker was not killed before the run finished; make the run longer"
    assert _without_runtime(labels.read_bytes()) == _without_runtime(local)
    assert _hashes(root) == before


def test_a_scheduler_that_goes_away_is_one_line_and_the_rerun_resumes(
        cluster: Cluster, dataset_and_local: tuple[Path, bytes], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    from mucaslam.cli.main import main

    root, local = dataset_and_local
    out = tmp_path / "labels.parquet"
    watcher = _when_parts(out, 2, lambda: os.kill(cluster.scheduler.pid, signal.SIGKILL))
    code = main(["label", str(root), "-o", str(out), "--scheduler", cluster.address, "--chunk-frames", "3",
                 "--n-features", "2000", "--no-progress"])
    watcher.join(timeout=5)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and err[-1].startswith("mucaslam: error: lost the Dask scheduler") and "Traceback" not in err
    parts = out.with_name(out.name + ".parts")
    kept = [p for p in parts.iterdir() if not p.name.startswith(".")]
    assert kept and not out.exists()
    assert main(["label", str(root), "-o", str(out), "--chunk-frames", "3", "--n-features", "2000",
                 "--no-progress"]) == 0  # resumed here, on this machine
    assert _without_runtime(out.read_bytes()) == _without_runtime(local)


def test_a_worker_that_does_not_see_the_dataset_is_named(cluster: Cluster, dataset_and_local: tuple[Path, bytes],
                                                         tmp_path: Path) -> None:
    from mucaslam.labels.dask_map import map_dask

    cfg = LabelConfig(scheduler=cluster.address, chunk_frames=3, progress=False)
    with pytest.raises(LabelError, match=r"2 of 2 Dask workers do not see the dataset at /nonexistent/ds"):
        list(map_dask([], "/nonexistent/ds", None, cfg))


def test_an_address_that_is_not_a_dask_scheduler_is_one_line(tmp_path: Path) -> None:
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]

    def answer() -> None:  # an HTTP server's reply to whatever it is sent
        conn, _ = server.accept()
        with conn:
            conn.recv(4096)
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)
            time.sleep(2)
    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    from mucaslam.labels.dask_map import connect

    try:
        with pytest.raises(LabelError) as err:
            connect(f"tcp://127.0.0.1:{port}")
    finally:
        server.close()
    assert "answered, but not as a Dask scheduler" in str(err.value)  # was a raw _ArrayMemoryError
    assert "\n" not in str(err.value)
