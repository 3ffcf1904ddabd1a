"""bench --peers: the rows' shape at a tiny scale, and the peers that cannot be imported (no timing is asserted)."""

from __future__ import annotations

import json
import sys

import pytest

from swarmfield.benchmarks import peers as bench_peers
from swarmfield.benchmarks.peers import INSTALL, PEERS
from swarmfield.cli import main

ROW = {"peer", "scenario", "n", "dim", "peer_s", "swarmfield_s", "ratio"}
TINY = ["bench", "--sizes", "50", "--steps", "1", "--no-baseline", "--peers", "--peer-scale", "0.01"]


@pytest.mark.heavy
def test_bench_peers_json_has_a_row_per_importable_peer(capsys):
    assert main([*TINY, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    have = [p for p in PEERS if bench_peers._importable(p)]
    rows, skipped = report["peers"], report["peers_skipped"]
    assert sorted({r["peer"] for r in rows}) == sorted(have)
    assert sorted(s["peer"] for s in skipped) == sorted(set(PEERS) - set(have))
    for r in rows:
        assert ROW <= set(r)
        assert r["peer_s"] > 0 and r["swarmfield_s"] > 0
        assert r["ratio"] == pytest.approx(r["swarmfield_s"] / r["peer_s"])
        assert r["dim"] == (3 if r["peer"] == "rvo23d" else 2)
    if "vmas" in have:
        assert sorted(r["n"] for r in rows if r["peer"] == "vmas") == [5, 20]
    if "pyrvo" in have:
        assert [r["n"] for r in rows if r["peer"] == "pyrvo"] == [200]


def test_peers_that_cannot_be_imported_are_skipped_with_their_install_command(monkeypatch, capsys):
    for name in ("pyrvo", "rvo23d", "vmas", "torch"):
        monkeypatch.setitem(sys.modules, name, None)  # as if not installed
    got = bench_peers.bench_peers(0.01, object, log=print)
    assert got["peers"] == []
    assert [s["peer"] for s in got["skipped"]] == list(PEERS)
    assert all(s["install"] == INSTALL[s["peer"]] and "pip install" in s["install"] for s in got["skipped"])
    assert all(s["reason"] == "not installed" for s in got["skipped"])
    out = capsys.readouterr().out
    for peer in PEERS:
        assert f"{peer}: skipped, not installed ({INSTALL[peer]})" in out


def test_bench_peers_human_output_has_a_line_per_peer(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "vmas", None)  # skipped, and said so
    monkeypatch.setitem(sys.modules, "rvo23d", None)
    monkeypatch.setattr(bench_peers, "_orca_peer", lambda peer, scale: dict(
        peer=peer, scenario="head_on", n=200, dim=2, peer_s=2.0, swarmfield_s=1.0, ratio=0.5,
    ))  # fmt: skip
    monkeypatch.setattr(bench_peers, "_importable", lambda p: p == "pyrvo")
    assert main([*TINY, "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "peer pyrvo: head_on, N = 200, 2-D: peer 2 s, swarmfield 1 s, swarmfield/peer 0.50" in out
    assert f"peer vmas: skipped, not installed ({INSTALL['vmas']})" in out
    assert f"peer rvo23d: skipped, not installed ({INSTALL['rvo23d']})" in out


def test_bench_peer_scale_out_of_range_is_one_line(capsys):
    assert main(["bench", "--peers", "--peer-scale", "0"]) == 2
    err = capsys.readouterr().err
    assert "--peer-scale" in err and len(err.strip().splitlines()) == 1
