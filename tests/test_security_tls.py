"""Mutual TLS between the router and the services (issue 6, item 6).

The committed templates ``config/router-tls.json5`` and ``config/peer-tls.json5`` are loaded and
only their certificate paths and endpoints replaced: a CA, a router certificate for 127.0.0.1, a
service certificate and an impostor's certificate (signed by another CA) are generated here with
``openssl``. A message goes through with the right certificates; a session without a certificate,
or with one of another CA, is refused: a client cannot even open, a peer opens alone and its
messages never reach the router (checked after a later, valid message did arrive).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

from services.runtime import free_tcp_port

REPO_ROOT = Path(__file__).resolve().parents[1]
ROUTER_TLS = REPO_ROOT / "config" / "router-tls.json5"
PEER_TLS = REPO_ROOT / "config" / "peer-tls.json5"
DEADLINE_S = 10.0
KEY = "mada/tls/cmd_vel"

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=30)


def _ca(folder: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", f"/CN={name}",
             "-keyout", str(folder / f"{name}.key"), "-out", str(folder / f"{name}.pem"),
             "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign")


def _leaf(folder: Path, name: str, ca: str) -> None:
    ext = folder / f"{name}.ext"
    ext.write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
                   "extendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", f"/CN={name}",
             "-keyout", str(folder / f"{name}.key"), "-out", str(folder / f"{name}.csr"))
    _openssl("x509", "-req", "-days", "2", "-in", str(folder / f"{name}.csr"),
             "-CA", str(folder / f"{ca}.pem"),
             "-CAkey", str(folder / f"{ca}.key"), "-CAcreateserial", "-out", str(folder / f"{name}.pem"),
             "-extfile", str(ext))


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("certs")
    _ca(folder, "mada-ca")
    _ca(folder, "other-ca")
    _leaf(folder, "router", "mada-ca")
    _leaf(folder, "service", "mada-ca")
    _leaf(folder, "impostor", "other-ca")
    return folder


def _router_conf(certs: Path, endpoint: str) -> zenoh.Config:
    conf = zenoh.Config.from_file(str(ROUTER_TLS))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(certs / "mada-ca.pem")))
    conf.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(certs / "router.key")))
    conf.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(certs / "router.pem")))
    return conf


def _service_conf(certs: Path, endpoint: str, identity: str | None, mode: str = "peer") -> zenoh.Config:
    """The peer template with the test's CA and ``identity``'s certificate (None: no certificate)."""
    conf = zenoh.Config.from_file(str(PEER_TLS))
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    tls = {"root_ca_certificate": str(certs / "mada-ca.pem"), "enable_mtls": identity is not None}
    if identity is not None:
        tls["connect_private_key"] = str(certs / f"{identity}.key")
        tls["connect_certificate"] = str(certs / f"{identity}.pem")
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return conf


class Received:
    """Payloads received by the router's subscriber (filled from zenoh's thread)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._items: list[bytes] = []

    def add(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self._items.append(sample.payload.to_bytes())
            self._cond.notify_all()

    def __contains__(self, payload: bytes) -> bool:
        with self._cond:
            return payload in self._items

    def wait_for(self, payload: bytes, timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: payload in self._items, timeout=timeout_s)


@pytest.fixture()
def router(certs):
    """(endpoint, received payloads) of a running mTLS router subscribed to KEY."""
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    got = Received()
    with zenoh.open(_router_conf(certs, endpoint)) as session:
        sub = session.declare_subscriber(KEY, got.add)
        yield endpoint, got
        sub.undeclare()


def _arrives(session: zenoh.Session, got: Received, payload: bytes) -> bool:
    """Put ``payload`` (again every 0.1 s until routes are up) until the router has it."""
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        session.put(KEY, payload)
        if got.wait_for(payload, timeout_s=0.1):  # a condition wait with a deadline
            return True
    return False


def test_the_templates_require_mutual_tls():
    for path in (ROUTER_TLS, PEER_TLS):
        link = json.loads(str(zenoh.Config.from_file(str(path))))["transport"]["link"]
        assert link["tls"]["enable_mtls"] is True and link["protocols"] == ["tls"], path
        assert link["tls"]["root_ca_certificate"], path


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_a_service_with_a_certificate_of_the_ca_exchanges_messages(certs, router, mode):
    endpoint, got = router
    with zenoh.open(_service_conf(certs, endpoint, "service", mode)) as session:
        assert len(list(session.info.routers_zid())) == 1
        assert _arrives(session, got, f"hello over mtls ({mode})".encode())


@pytest.mark.parametrize("identity", [None, "impostor"], ids=["no-certificate", "other-ca"])
def test_a_session_without_a_valid_certificate_is_refused(certs, router, identity):
    endpoint, got = router
    with pytest.raises(zenoh.ZError):  # a client needs the router: it cannot open at all
        zenoh.open(_service_conf(certs, endpoint, identity, mode="client"))
    with zenoh.open(_service_conf(certs, endpoint, identity, mode="peer")) as intruder:
        intruder.put(KEY, b"intruder")
        with zenoh.open(_service_conf(certs, endpoint, "service")) as good:
            assert _arrives(good, got, b"after the intruder")
        assert list(intruder.info.routers_zid()) == []
        assert b"intruder" not in got


def test_a_plain_tcp_session_cannot_reach_the_tls_router(certs, router):
    endpoint, _got = router
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint.replace("tls/", "tcp/")]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf)
