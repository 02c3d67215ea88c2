"""The authorised swarm flies over mutual TLS + ACL while intruders try to steer it (issue 6).

`ddsmc demo --tls` in-process: 3 SITL vehicles, 3 agent processes and the leader, every link
tls/127.0.0.1 with the swarm CA and ACL made by the code `ddsmc certs` uses. During the flight two
hostile sessions, both holding certificates signed by the swarm CA and both running *without* an ACL
of their own (as a compromised node would), publish correctly encoded messages at the control rate:

* ``intruder``: a CN the ACL does not know (a member of nothing);
* ``drone-2``: drone 2's real certificate in a second session (a stolen key), publishing what only
  drone 1 and the leader may publish.

They send a LAND command, a state for drone 1 and a leader state, each with a sequence number far above
the real one, so one delivered message would win every replay check and show: an early LAND in the
agents' logs, a drone 1 at 777 m in drones 2 and 3's flight logs, a leader at 888 m in any flight log,
and a formation error of hundreds of metres. None of that may happen; the swarm must reach formation
and land. Wall time ≈ 40 s (most of it take-off and landing at the stub's real-time speeds).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import re
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip("cryptography")
zenoh = pytest.importorskip("zenoh")

from agent.commands import certs  # noqa: E402 - after the importorskip guards
from agent.io import zenoh_security as zs  # noqa: E402
from agent.io.keys import command_key, leader_key, state_key  # noqa: E402
from agent.io.log_format import read_records, segments  # noqa: E402
from agent.io.messages import (  # noqa: E402
    CommandKind,
    CommandMsg,
    LeaderMsg,
    MessageError,
    Phase,
    StateMsg,
    decode,
    encode,
)
from agent.records.tick import TickRecord  # noqa: E402
from sitl.demo import run_demo  # noqa: E402

pytestmark = [pytest.mark.sitl, pytest.mark.slow]

FORMATION_S = 12.0
FORGED_SEQ = 2**31  # far above any real sequence number: a delivered forgery would win every replay check
FORGED_DRONE1 = (777.0, 777.0, -77.0)
FORGED_LEADER = (888.0, 888.0, -88.0)
PUBLISH_HZ = 50.0
# Agents' log lines: "2026-12-14 04:32:34,815 INFO ddsmc.agent: drone 2: swarm command TAKEOFF".
_CMD_LINE = re.compile(r"^(\S+ \S+) INFO ddsmc\.agent: drone \d+: swarm command (\w+)", re.M)


class Intruders:
    """Two hostile sessions on the demo's swarm, driven by the leader's per-tick hook.

    The sessions are opened and fed on their own thread so the leader's 50 Hz loop is not held up by
    TLS handshakes. The attack runs from the first leader tick (take-off included) until the leader
    commands LAND; the hook notes the wall time of the last tick before that LAND.
    """

    def __init__(self, out: Path) -> None:
        self.out = out
        self.done = threading.Event()
        self.thread: threading.Thread | None = None
        self.leader_land_after: float | None = None
        """Wall time of the last leader tick before LAND was published: any real LAND is later."""
        self.t0_seen = False
        self.sent = 0
        self.rounds = 0
        """Rounds of forgeries (every key from both sessions) put so far."""
        self.formation_rounds_from: int | None = None
        self.formation_rounds = 0
        """Rounds put between START (formation t = 0) and LAND."""
        self.received: dict[str, int] = {"intruder": 0, "drone-2": 0}
        self.peers: dict[str, int] = {}
        self.error: BaseException | None = None
        self._last_wall = 0.0

    # -- leader thread -----------------------------------------------------------------------------
    def hook(self, core: Any, now: float) -> None:
        if self.thread is None:
            # Configs and certificates exist once the agents are started, which is before the first tick.
            self.thread = threading.Thread(target=self._run, name="intruders", daemon=True)
            self.thread.start()
        if core.t0 is not None:
            self.t0_seen = True
            if self.formation_rounds_from is None:
                self.formation_rounds_from = self.rounds
        if core.mode is CommandKind.LAND and self.leader_land_after is None:
            self.leader_land_after = self._last_wall
            start = self.rounds if self.formation_rounds_from is None else self.formation_rounds_from
            self.formation_rounds = self.rounds - start
            self.done.set()
        self._last_wall = time.time()

    # -- intruder thread ---------------------------------------------------------------------------
    def _endpoints(self) -> tuple[str, list[str], list[int]]:
        cfgs = [yaml.safe_load(p.read_text()) for p in sorted((self.out / "configs").glob("drone-*.yaml"))]
        swarm = cfgs[0]["swarm"]
        eps = {ep for c in cfgs for ep in (*c["zenoh"]["listen"], *c["zenoh"]["connect"])}
        return swarm, sorted(eps), sorted(c["drone_id"] for c in cfgs)

    def _session(self, swarm: str, ids: list[int], cn: str, cert_dir: Path, endpoints: list[str]) -> Any:
        tls = self.out / "tls"
        cfg = zs.node_config(swarm=swarm, drone_ids=ids, ca_certificate=tls / "ca.pem",
                             certificate=cert_dir / f"{cn}.pem", private_key=cert_dir / f"{cn}-key.pem",
                             connect=endpoints, acl=False)
        c = zenoh.Config.from_json5(json.dumps(cfg))
        c.insert_json5("connect/timeout_ms", "-1")  # agents may still be starting: keep dialling
        return zenoh.open(c)

    def _run(self) -> None:
        try:
            with contextlib.ExitStack() as stack:
                swarm, endpoints, ids = self._endpoints()
                tls = self.out / "tls"
                ca = certs.IssuedCert("ca", (tls / "ca.pem").read_bytes(), (tls / "ca-key.pem").read_bytes())
                stranger = certs.issue_node_cert(ca, "intruder", hosts=["127.0.0.1"])
                sdir = self.out / "intruder"
                sdir.mkdir()
                (sdir / "intruder.pem").write_bytes(stranger.cert_pem)
                (sdir / "intruder-key.pem").write_bytes(stranger.key_pem)
                sessions = {"intruder": self._session(swarm, ids, "intruder", sdir, endpoints),
                            "drone-2": self._session(swarm, ids, "drone-2", tls, endpoints)}
                for name, s in sessions.items():
                    stack.callback(s.close)  # an open session hangs the interpreter at exit

                    def count(sample: Any, name: str = name) -> None:
                        # A session's own puts come back to its own subscriber: count only the swarm's.
                        if not _is_forged(sample.payload.to_bytes()):
                            self.received[name] += 1

                    stack.callback(s.declare_subscriber(f"{swarm}/**", count).undeclare)
                pubs = [(s.declare_publisher(k), k) for s in sessions.values()
                        for k in (command_key(swarm), state_key(swarm, 1), leader_key(swarm))]
                k = 0
                while not self.done.is_set():
                    k += 1
                    wall = time.time()
                    forged = {
                        command_key(swarm): CommandMsg(FORGED_SEQ + k, wall, CommandKind.LAND),
                        state_key(swarm, 1): StateMsg(1, FORGED_SEQ + k, wall, FORGED_DRONE1, (0.0, 0.0, 0.0),
                                                      Phase.FORMATION, 1, True, False),
                        leader_key(swarm): LeaderMsg(FORGED_SEQ + k, wall, 1.0, FORGED_LEADER, (0.0, 0.0, 0.0)),
                    }
                    for pub, key in pubs:
                        pub.put(encode(forged[key]))
                        self.sent += 1
                    self.rounds += 1
                    time.sleep(1.0 / PUBLISH_HZ)
                self.peers = {name: len(list(s.info.peers_zid())) for name, s in sessions.items()}
        except BaseException as exc:  # surfaced by the test: a silent intruder would prove nothing
            self.error = exc


def _is_forged(payload: bytes) -> bool:
    try:
        msg = decode(payload)
    except MessageError:  # e.g. the agents' diag messages: not ours
        return False
    return msg.seq >= FORGED_SEQ


def _command_lines(log_text: str) -> list[tuple[float, str]]:
    out = []
    for stamp, kind in _CMD_LINE.findall(log_text):
        t = dt.datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()  # local time, like asctime
        out.append((t, kind))
    return out


def _ticks(flight_dir: Path, drone: int) -> list[TickRecord]:
    return [r for seg in segments(flight_dir / f"drone-{drone}") for r in read_records(seg)
            if isinstance(r, TickRecord)]


def _near(p: Any, q: tuple[float, float, float], tol_m: float = 50.0) -> bool:
    return p is not None and float(np.linalg.norm(np.asarray(p[:3], float) - np.asarray(q))) < tol_m


@pytest.mark.timeout(150)
def test_swarm_flies_over_tls_acl_and_intruders_cannot_steer_it(tmp_path):
    started = time.monotonic()
    intruders = Intruders(tmp_path)
    try:
        res = run_demo(drones=3, duration_s=FORMATION_S, out=tmp_path, batch=False, live=False, tls=True,
                       hook=intruders.hook)
    finally:
        intruders.done.set()
        if intruders.thread is not None:
            intruders.thread.join(10.0)
    wall_s = time.monotonic() - started
    truth = np.load(tmp_path / "truth.npz")
    # From 8 s: PX4's plant brings a 2-3 m start in within about 5 s.
    window = (truth["t"] >= 8.0) & (truth["t"] <= FORMATION_S)
    # One line of evidence, shown with the captured output when an assertion below fails.
    print(f"tls flight: wall {wall_s:.1f} s, ok {res.ok} {res.reasons}, error mean/max t in [8, {FORMATION_S:g}] s "
          f"{np.mean(truth['error_estimate'][window]) if window.any() else float('nan'):.4f}/"
          f"{np.max(truth['error_estimate'][window]) if window.any() else float('nan'):.4f} m (estimates), rounds "
          f"{intruders.rounds} ({intruders.formation_rounds} in formation), puts {intruders.sent}, "
          f"peers {intruders.peers}, swarm samples received {intruders.received}, error {intruders.error!r}")

    # The attack really ran, over TLS links the swarm CA let through: only the ACL stands in its way.
    assert intruders.error is None, repr(intruders.error)
    assert intruders.t0_seen and intruders.leader_land_after is not None
    # Throughout formation, not just before it (half the nominal rate: margin for a loaded machine).
    assert intruders.formation_rounds > 0.5 * PUBLISH_HZ * FORMATION_S, (intruders.formation_rounds, intruders.sent)
    assert intruders.peers["intruder"] >= 1 and intruders.peers["drone-2"] >= 1, intruders.peers
    # drone-2's certificate is a member (egress allows it the swarm's traffic, so it also learnt the
    # routes its forgeries took to the agents' ingress); the unknown CN gets nothing at all.
    assert intruders.received["drone-2"] > 0
    assert intruders.received["intruder"] == 0

    # The authorised swarm flew: up, into formation, down, every agent exited cleanly.
    assert res.ok, res.reasons
    assert res.summary["landed"] and set(res.summary["phases"].values()) == {"LANDED"}
    assert window.sum() > 50
    # Centimetres on the estimates the agents fly on when healthy (PX4 SITL's estimate errors, the batch
    # simulator's level), the truth another few decimetres (the estimator's own error); one forged
    # state of drone 1 at 777 m would put its followers hundreds of metres off. Bounds with margin for
    # a loaded 2-core machine, still far below that.
    est = truth["error_estimate"][window]
    assert float(np.mean(est)) < 0.15, est
    assert float(np.max(est)) < 0.4, est
    assert float(np.max(truth["error"][window])) < 1.0, truth["error"][window]

    # No forged command reached an agent: TAKEOFF, START, then LAND only after the leader sent it.
    for i in (1, 2, 3):
        text = (tmp_path / "logs" / f"agent-{i}.log").read_text()
        cmds = _command_lines(text)
        assert [k for _, k in cmds] == ["TAKEOFF", "START", "LAND"], (i, cmds)
        # 0.1 s for the log's millisecond truncation and clock reads; a forgery lands seconds earlier.
        assert cmds[-1][0] >= intruders.leader_land_after - 0.1, (i, cmds[-1], intruders.leader_land_after)
        assert "FORMATION -> LANDING" in text and "LANDING -> LANDED" in text

    # No forged state reached the controllers: what drones 2 and 3 saw of drone 1, and what every drone
    # saw of the leader, is in their flight logs, tick by tick.
    (flight,) = sorted((tmp_path / "flights").iterdir())
    for i in (1, 2, 3):
        ticks = _ticks(flight, i)
        steps = [r.control for r in ticks if r.control is not None]
        assert len(steps) > 0.5 * FORMATION_S * 50 and ticks
        if i in (2, 3):  # drone 1 is their neighbour in the paper's V
            # Steps carry fresh neighbours only: a loaded tick may miss drone 1, most must not.
            seen = [s.inputs.neighbours[1][0] for s in steps if 1 in s.inputs.neighbours]
            assert len(seen) > 0.8 * len(steps), (i, len(seen), len(steps))
            assert not any(_near(p, FORGED_DRONE1) for p in seen)
            heard = [r.neighbours[1] for r in ticks if 1 in r.neighbours]
            assert heard and all(h.seq < FORGED_SEQ for h in heard)
        leaders = [r.leader for r in ticks if r.leader is not None]
        assert leaders and all(ld.seq < FORGED_SEQ for ld in leaders)
        assert not any(_near(ld.position, FORGED_LEADER) for ld in leaders)
    assert wall_s < 90, wall_s  # the budget is ~60 s; 90 leaves room for a loaded machine
