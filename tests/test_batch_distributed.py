"""The batch on a real Dask cluster (a scheduler and two worker processes
started here, reached over tcp://127.0.0.1), and a batch SIGKILLed halfway
then rerun: both must give the catalogue of a plain process-pool run."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cyclerkit.archive import batch
from tests.test_batch import assert_same_catalogue, make_archive

REPO = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    root = tmp_path_factory.mktemp("archive") / "lab"
    make_archive(root, n_arbin=6, n_maccor=6, extras=True)
    reference = tmp_path_factory.mktemp("ref") / "catalogue"
    batch([root], reference, jobs=1)
    return root, reference


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    pytest.importorskip("distributed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = dict(env=_env(), cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                  start_new_session=True)
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], **common)]
    try:
        import distributed
        deadline = time.monotonic() + 60
        client = None
        while client is None:
            try:
                client = distributed.Client(address, timeout="2s")
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nworkers", "2",
                                       "--nthreads", "1", "--no-dashboard", "--local-directory", str(tmp_path)],
                                      **common))
        client.wait_for_workers(2, timeout=90)
        client.close()
        yield address
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


@pytest.mark.slow
def test_dask_cluster_gives_the_process_pool_catalogue(lab, dask_cluster, tmp_path):
    root, serial = lab
    reference = tmp_path / "pool_catalogue"
    batch([root], reference, jobs=2)
    assert_same_catalogue(serial, reference)
    out = tmp_path / "dask_catalogue"
    cat = batch([root], out, scheduler=dask_cluster)
    assert cat.done > 10 and cat.failed == 3
    # the two worker processes both took files
    assert len(cat.worker_peak_rss_MB) == 2
    assert_same_catalogue(reference, out)


def _parts(folder: Path) -> int:
    j = folder / "journal"
    return len([p for p in j.glob("*-chunk.parquet")]) if j.is_dir() else 0


def _no_half_written_file(folder: Path) -> None:
    """Every visible Parquet file of the catalogue opens (temporaries are hidden .*.tmp)."""
    for p in folder.rglob("*.parquet"):
        pq.ParquetFile(p)  # raises on a truncated file


@pytest.mark.parametrize("jobs,kill_after_parts", [(1, 1), pytest.param(2, 3, marks=pytest.mark.slow)])
def test_sigkill_halfway_then_rerun(lab, tmp_path, jobs, kill_after_parts):
    root, reference = lab
    out = tmp_path / "catalogue"
    script = ("import sys; from cyclerkit.archive import batch; "
              "batch([sys.argv[1]], sys.argv[2], jobs=int(sys.argv[3]), chunk_files=2)")
    proc = subprocess.Popen([sys.executable, "-c", script, str(root), str(out), str(jobs)], env=_env(),
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while _parts(out) < kill_after_parts and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, f"the batch ended before it could be killed: {proc.stderr.read()!r}"
    os.killpg(proc.pid, signal.SIGKILL)  # the batch and its workers, mid-work
    proc.wait(timeout=30)
    assert not (out / "files.parquet").exists()  # it never got to publish
    _no_half_written_file(out)
    again = batch([root], out, jobs=1)
    assert again.skipped >= 2 * kill_after_parts - 1  # what the killed run finished is not redone
    assert not list(out.rglob("*.tmp"))
    _no_half_written_file(out)
    assert_same_catalogue(reference, out)
    # and a second rerun has nothing left to do
    third = batch([root], out, jobs=1)
    assert third.done == 0 and third.failed == 0
    assert_same_catalogue(reference, out)
