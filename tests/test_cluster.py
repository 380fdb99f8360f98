"""The sweep on a cluster: workers that cannot see the client's files, started as on other machines.

A ``dask worker`` runs in its own mount namespace (``unshare -m``), where a tmpfs hides the directory that holds
the client's FMUs and gives the worker a temporary directory of its own: it is another machine as far as files
go. The sweep must ship the FMUs to it and give the same results as a local run.
"""

from __future__ import annotations

import importlib.util
import shutil
import socket
import ssl
import subprocess
import sys
from pathlib import Path

import pytest
from tools import needs_tool, require_tool

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("cluster")]
_distributed = needs_tool("distributed", importlib.util.find_spec("distributed") is not None, "the [sweep] extra")

#: The result columns two runs of the same samples must agree on (not where or how long they ran).
SAME = ("success", "t_fall", "late_max_abs_theta_b", "sup_abs_tau_tilde_d1", "sup_abs_tau_tilde_d2", "max_abs_u")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _unshare_permitted(probe: Path) -> str:
    """Why a mount namespace with a tmpfs cannot be made here, or '' if it can."""
    if shutil.which("unshare") is None:
        return "no unshare command"
    probe.mkdir(exist_ok=True)
    p = subprocess.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs tmpfs {probe}"], capture_output=True, text=True)
    return "" if p.returncode == 0 else f"unshare -m with a tmpfs is not permitted: {p.stderr.strip()}"


def _wait_for_workers(address: str, n: int, timeout: float = 60.0, **client_kwargs) -> None:
    from distributed import Client

    with Client(address, timeout=timeout, **client_kwargs) as client:
        client.wait_for_workers(n, timeout=timeout)


@pytest.fixture
def scheduler():
    """A ``dask scheduler`` process on localhost, as one starts it on a head node."""
    port = _free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield f"tcp://127.0.0.1:{port}"
    finally:
        process.terminate()
        process.wait(timeout=30)


@pytest.fixture
def hidden_worker(scheduler, fmus, tmp_path, tmp_path_factory):
    """A worker that cannot see this test session's files (the FMUs built for it and the client's copy): a tmpfs
    over the session's temporary root, which is also the worker's own TMPDIR."""
    reason = _unshare_permitted(tmp_path / "probe")
    require_tool("unshare -m with a tmpfs (root, util-linux)", not reason, reason)
    hidden = tmp_path_factory.getbasetemp()
    client_dir = tmp_path / "client"
    shutil.copytree(fmus, client_dir / "fmus")
    log = tmp_path / "worker.log"
    script = (
        f"mount -t tmpfs tmpfs {hidden} && export TMPDIR={hidden} && "
        f"exec {sys.executable} -m dask worker {scheduler} --nworkers 1 --nthreads 1 --no-dashboard --name hidden"
    )
    with log.open("w") as out:
        process = subprocess.Popen(["unshare", "-m", "sh", "-c", script], stdout=out, stderr=subprocess.STDOUT)
    try:
        try:
            _wait_for_workers(scheduler, 1)
        except Exception:
            pytest.fail(f"the hidden worker did not join: {log.read_text()[-2000:]}")
        yield client_dir / "fmus"
    finally:
        process.terminate()
        process.wait(timeout=30)


def test_a_worker_that_cannot_see_the_fmus_runs_the_sweep(scheduler, hidden_worker, fmus, tmp_path):
    import pandas as pd
    from distributed import Client

    from mwip_cosim.studies.shipping import CACHE_DIR, FmuBundle
    from mwip_cosim.studies.sweep import sweep

    client_fmus = hidden_worker
    with Client(scheduler) as client:  # the premise: its only worker is blind to every file of this session
        (address,) = client.scheduler_info()["workers"]
        assert client.run(lambda: [Path(client_fmus).exists(), Path(fmus).exists()]) == {address: [False, False]}
    remote = pd.read_parquet(sweep(client_fmus, tmp_path / "remote", samples=3, stop_time=2.0, scheduler=scheduler))
    local = pd.read_parquet(sweep(client_fmus, tmp_path / "local", samples=3, stop_time=2.0, workers=1))
    assert (remote["error"] == "").all(), remote["error"].tolist()
    assert set(remote["worker"]) == {address}
    same = [c for c in remote.columns if c not in ("wall_time", "worker")]
    assert remote[same].equals(local[same])
    # The files came by shipping: they are in the hidden worker's own cache, under its digest.
    digest = FmuBundle.from_directory(client_fmus, ["MwipPlant.fmu", "TsmcNdoController.fmu"]).digest

    def cached() -> bool:
        import os
        import tempfile

        return (Path(tempfile.gettempdir()) / f"{CACHE_DIR}-{os.getuid()}" / digest / "MwipPlant.fmu").is_file()

    with Client(scheduler) as client:
        assert client.run(cached) == {address: True}


def test_the_local_cluster_listens_on_localhost_only_without_a_dashboard(fmus, tmp_path, monkeypatch):
    """Nobody else in: the sweep's own cluster takes no connection from another machine, and serves no dashboard."""
    import urllib.error
    import urllib.request

    import distributed

    seen = {}
    real = distributed.LocalCluster

    def spy(*args, **kwargs):
        seen["kwargs"] = kwargs
        cluster = real(*args, **kwargs)
        http = cluster.scheduler.http_server
        seen["listening"] = [cluster.scheduler_address] + [
            a for w in cluster.workers.values() for a in (w.address, w.worker_address)
        ]
        seen["http"] = sorted({s.getsockname()[0] for s in http._sockets.values()})
        port = next(iter(http._sockets.values())).getsockname()[1]
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=10)
            seen["status"] = 200
        except urllib.error.HTTPError as exc:
            seen["status"] = exc.code
        return cluster

    monkeypatch.setattr(distributed, "LocalCluster", spy)
    from mwip_cosim.studies.sweep import sweep

    sweep(fmus, tmp_path / "s", samples=1, stop_time=0.1, workers=1)
    assert len(seen["listening"]) == 3 and all(a.startswith("tcp://127.0.0.1:") for a in seen["listening"])
    assert seen["http"] == ["127.0.0.1"]  # its health and metrics routes, on localhost
    assert seen["status"] == 404  # no dashboard
    # ... by the sweep's own choice, not because bokeh happens to be missing here.
    assert seen["kwargs"]["dashboard_address"] is None and seen["kwargs"]["host"] == "127.0.0.1"


def test_shipped_fmus_are_written_once_per_content(fmus, tmp_path, monkeypatch):
    import tempfile

    from mwip_cosim.studies import shipping
    from mwip_cosim.studies.shipping import FmuBundle

    writes = []
    real = tempfile.mkdtemp
    monkeypatch.setattr(shipping.tempfile, "mkdtemp", lambda **kw: writes.append(kw) or real(**kw))
    bundle = FmuBundle.from_directory(fmus, ["MwipPlant.fmu", "TsmcNdoController.fmu"])
    first = bundle.directory(tmp_path)
    assert bundle.directory(tmp_path) == first and len(writes) == 1
    assert sorted(p.name for p in first.iterdir()) == ["MwipPlant.fmu", "TsmcNdoController.fmu"]
    assert (first / "MwipPlant.fmu").read_bytes() == (fmus / "MwipPlant.fmu").read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == [bundle.digest]  # nothing partial left beside it
    corrupt = FmuBundle(bundle.digest, ((bundle.files[0][0], b"x"), *bundle.files[1:]))
    from mwip_cosim.master import CosimError

    with pytest.raises(CosimError, match="do not match"):
        corrupt.directory(tmp_path / "other")
    # A cached folder that someone changed is refused, not used.
    (tmp_path / "changed").mkdir()
    changed = bundle.directory(tmp_path / "changed")
    (changed / "MwipPlant.fmu").write_bytes(b"other code")
    shipping._CHECKED.clear()
    with pytest.raises(CosimError, match="does not hold the FMUs"):
        bundle.directory(tmp_path / "changed")


def test_the_cache_is_the_users_own(tmp_path, monkeypatch):
    import os

    from mwip_cosim.master import CosimError
    from mwip_cosim.studies.shipping import CACHE_DIR, cache_root

    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    root = cache_root()
    assert root == tmp_path / f"{CACHE_DIR}-{os.getuid()}" and (root.stat().st_mode & 0o777) == 0o700
    root.chmod(0o777)
    with pytest.raises(CosimError, match="others may write"):
        cache_root()
    root.rmdir()
    (tmp_path / "elsewhere").mkdir()
    root.symlink_to(tmp_path / "elsewhere")
    with pytest.raises(CosimError, match="a link"):
        cache_root()


@pytest.fixture
def certificates(tmp_path):
    """A CA and a certificate for 127.0.0.1 signed by it (openssl), as an operator makes them for a cluster; and a
    certificate of another CA, a stranger's."""
    require_tool("openssl", why="makes the cluster's certificates")
    d = tmp_path / "tls"
    d.mkdir()
    (d / "san.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")

    def openssl(command: str) -> None:
        subprocess.run(["openssl", *command.split()], cwd=d, check=True, capture_output=True)

    for ca, node in (("ca", "node"), ("other_ca", "other")):
        openssl(f"req -x509 -newkey rsa:2048 -nodes -keyout {ca}.key -out {ca}.pem -days 1 -subj /CN={ca}")
        openssl(f"req -newkey rsa:2048 -nodes -keyout {node}.key -out {node}.csr -subj /CN=localhost")
        openssl(
            f"x509 -req -in {node}.csr -CA {ca}.pem -CAkey {ca}.key -CAcreateserial -out {node}.pem -days 1 "
            "-extfile san.cnf"
        )
    return {
        "ca": d / "ca.pem",
        "cert": d / "node.pem",
        "key": d / "node.key",
        "other_cert": d / "other.pem",
        "other_key": d / "other.key",
    }


@pytest.fixture
def tls_cluster(certificates):
    """A TLS-only scheduler and one worker, both with the certificate: ``dask scheduler --protocol tls``."""
    port = _free_port()
    tls = [
        "--tls-ca-file",
        str(certificates["ca"]),
        "--tls-cert",
        str(certificates["cert"]),
        "--tls-key",
        str(certificates["key"]),
    ]
    scheduler = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dask",
            "scheduler",
            "--protocol",
            "tls",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--no-dashboard",
            *tls,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    address = f"tls://127.0.0.1:{port}"
    worker = subprocess.Popen(
        [sys.executable, "-m", "dask", "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard", *tls],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield address
    finally:
        for process in (worker, scheduler):
            process.terminate()
            process.wait(timeout=30)


def test_the_sweep_runs_on_a_tls_only_cluster_and_a_client_without_the_certificate_is_refused(
    tls_cluster, certificates, fmus, tmp_path
):
    import dask
    import pandas as pd
    from distributed import Client
    from distributed.security import Security

    from mwip_cosim.master import CosimError
    from mwip_cosim.studies.sweep import sweep

    config = {
        "distributed.comm.require-encryption": True,
        "distributed.comm.tls.ca-file": str(certificates["ca"]),
        "distributed.comm.tls.client.cert": str(certificates["cert"]),
        "distributed.comm.tls.client.key": str(certificates["key"]),
    }
    with dask.config.set(config):  # dask's security configuration, as a user sets it in ~/.config/dask
        _wait_for_workers(tls_cluster, 1)
        table = pd.read_parquet(sweep(fmus, tmp_path / "s", samples=2, stop_time=1.0, scheduler=tls_cluster))
    assert (table["error"] == "").all() and table["success"].all()
    # Trusting the CA is not enough: the scheduler wants the client's certificate (TLS 1.3 sends the refusal
    # after the handshake, so it shows at the first read).
    host, port = tls_cluster.removeprefix("tls://").split(":")

    def refusal(context: ssl.SSLContext) -> str:
        with socket.create_connection((host, int(port)), timeout=10) as raw:
            with pytest.raises(ssl.SSLError) as error:
                with context.wrap_socket(raw, server_hostname=host) as tls:
                    tls.recv(1)
        return str(error.value)

    anonymous = ssl.create_default_context(cafile=str(certificates["ca"]))
    assert "CERTIFICATE_REQUIRED" in refusal(anonymous)  # the server's alert, not the client's own check
    stranger = ssl.create_default_context(cafile=str(certificates["ca"]))  # a certificate of another CA
    stranger.load_cert_chain(str(certificates["other_cert"]), str(certificates["other_key"]))
    assert "UNKNOWN_CA" in refusal(stranger)
    # The control: with the certificate, a dask client gets in.
    with Client(
        tls_cluster,
        security=Security(
            **{
                "tls_ca_file": str(certificates["ca"]),
                "tls_client_cert": str(certificates["cert"]),
                "tls_client_key": str(certificates["key"]),
                "require_encryption": True,
            }
        ),
        timeout=10,
    ) as client:
        assert len(client.scheduler_info()["workers"]) == 1
    # Without any TLS configuration the sweep stops with one line.
    with pytest.raises(CosimError, match="cannot reach the dask scheduler"):
        sweep(fmus, tmp_path / "t", samples=1, stop_time=0.1, scheduler=tls_cluster, connect_timeout=5)


def test_a_worker_that_runs_another_mwip_cosim_stops_the_sweep_in_one_line(fmus, tmp_path, monkeypatch):
    """The worker plugin compares the worker's version with the client's: a mismatch is no result, it stops."""
    from mwip_cosim.master import CosimError
    from mwip_cosim.studies import sweep as sweep_module

    monkeypatch.setattr(sweep_module, "_version", lambda: "0.0.0+another")  # the client's side only
    with pytest.raises(CosimError, match=r"cannot take the FMUs: .*runs mwip-cosim .*, the client 0\.0\.0\+another"):
        sweep_module.sweep(fmus, tmp_path / "s", samples=1, stop_time=0.1, workers=1)
    assert not (tmp_path / "s" / "results.parquet").exists()
