"""Shared fixtures. The fake cabinet used by the protocol/client tests lives in wire_peer.py."""

from __future__ import annotations

import os
import sys

# Before any test module imports MuJoCo: pictures render offscreen with EGL on a headless machine
# (cabinet_emulator and iiwa_envs set the same, but a test may import mujoco first).
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from libiiwa import LibIiwa
from wire_peer import HOST, WirePeer


@pytest.fixture
def make_peer():
    """``make_peer(**options)`` → a WirePeer (not yet listening or dialling), closed after the test."""
    peers = []

    def make(**options) -> WirePeer:
        peer = WirePeer(**options)
        peers.append(peer)
        return peer

    yield make
    for peer in peers:
        peer.close()


@pytest.fixture
def wire(make_peer):
    """``wire(client_options=None, **peer_options)`` → (client, peer): ``LibIiwa.connect`` to a
    listening WirePeer of the same precision. Every exchange is bounded (timeout 5 s by default);
    clients are shut down before their peers close."""
    clients = []

    def make(client_options=None, **peer_options):
        peer = make_peer(**peer_options).listen()
        options = {"timeout": 5.0, "connect_timeout": 5.0, "double_precision": peer.double_precision}
        options.update(client_options or {})
        client = LibIiwa.connect(HOST, peer.port, **options)
        clients.append(client)
        return client, peer

    yield make
    for client in clients:
        client.shutdown()


@pytest.fixture(scope="session")
def bare_dask_cluster(tmp_path_factory):
    """``dask scheduler`` and ``dask worker --nworkers 2`` as separate processes, started from the
    repository root with nothing of the checkout on their path (tests/dask_processes.py)."""
    pytest.importorskip("distributed")
    from dask_processes import dask_cluster

    with dask_cluster(tmp_path_factory.mktemp("dask"), workers=2) as cluster:
        yield cluster
