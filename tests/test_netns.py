"""The README's two-host split across real network stacks: host A (router, plant, explorer) and
host B (learner, recorder) as network namespaces joined through a relay (``tests/netns.py``),
with the A-B link's faults injected from outside during one realtime run:

    0-8 s   no fault                     (the baseline)
    8 s     link down 1 s
    17 s    link down 10 s
    35 s    delay 50 ms each way, 8 s
    51 s    loss 5 % (a retransmission's 0.2 s), 8 s
    67 s    end (3 s more to catch up)

Measured per fault, from host B's recording and host A's log: deadlines missed on host A
(target 0: control must not depend on host B), the age of the explorer's weights during the
fault (time from the fault's start to its first action on newer weights than it had then),
the learner's catch-up after it, and the transitions the explorer sent that the learner's
database lacks (target 0). The figures go to docs/reliability.md
(``python -m pytest -m realtime tests/test_netns.py -s``)."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from dataclasses import dataclass

import pytest

from irl.services.process import is_stepping
from irl.services.recordings import iter_messages
from irl.services.store import TRANSITIONS, read_transitions, store_dir_of
from tests import netns
from tests.conftest import beside_the_others, free_port_block
from tests.hoststalls import HostWatch, host_or_ours
from tests.test_deploy import CERTS_IN_FILES, deploy_copy, make_certs

WHY_NOT = netns.available()
pytestmark = [pytest.mark.skipif(WHY_NOT is not None, reason=str(WHY_NOT)),
              pytest.mark.realtime, pytest.mark.slow]


@dataclass
class Fault:
    name: str
    at: float  # s after the plant's first state
    length: float  # s


FAULTS = [Fault("link down 1 s", 8.0, 1.0), Fault("link down 10 s", 17.0, 10.0),
          Fault("delay 50 ms each way", 35.0, 8.0), Fault("loss 5 % (0.2 s RTO)", 51.0, 8.0)]
END_S = 67.0
CATCH_UP_S = 3.0


def _inject(net: netns.TwoHosts, relay: netns.Relay, f: Fault, on: bool) -> None:
    if f.name.startswith("link down"):
        net.link(net.b, up=not on)
    elif f.name.startswith("delay"):
        relay.delay_s = 0.05 if on else 0.0
    else:
        relay.loss = 0.05 if on else 0.0


@pytest.fixture(scope="module")
def split_run(tmp_path_factory):
    """One realtime cart-pole IRAWC run split over the two namespaces, faults on schedule;
    no other test runs beside it (conftest ``beside_the_others``, exclusive, as a realtime
    test's own: held shared, it ran beside the other worker's tests and once missed a deadline
    with no stall of the host's around it, in a CI run at d472bf4). Released before its tests,
    which take it again."""
    with beside_the_others(alone=True):
        return _split_run(tmp_path_factory)


def _split_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("netns")
    port = free_port_block(1)
    root = tmp / "checkout"
    deploy_copy(root / "deploy", port).rename(root / "deploy" / "zenoh")
    with netns.TwoHosts() as net:
        make_certs(root / CERTS_IN_FILES, net.b.peer, "127.0.0.1", "localhost")
        tls = root / "deploy" / "zenoh" / "tls"
        for p in ("learner", "recorder"):  # host B reaches host A's router through the relay
            f = tls / f"{p}.json5"
            f.write_text(f.read_text().replace(f"tls/127.0.0.1:{port}",
                                               f"tls/{net.b.peer}:{port}"))
        relay = netns.Relay((net.b.peer, port), (net.a.addr, port))
        run = ["--profile", "cartpole-irawc", "--run-id", "split1", "--clock", "realtime",
               "--trials", "100000", "--until", "off", "--recordings", "rec",
               "--set", "zenoh.config_dir=deploy/zenoh/tls"]
        logs = {}

        def start(host: netns.Host, argv: list[str], name: str) -> subprocess.Popen:
            logs[name] = open(tmp / f"{name}.log", "w")  # noqa: SIM115 - closed below
            return subprocess.Popen(host.cmd([sys.executable, "-m", "irl.tools", *argv]),
                                    cwd=root, stdout=logs[name], stderr=subprocess.STDOUT)

        procs = {"router": start(net.a, ["router", "--config", "deploy/zenoh/tls/router.json5"],
                                 "router")}
        time.sleep(1.0)
        for name, host in (("recorder", net.b), ("learner", net.b), ("explorer", net.a),
                           ("plant", net.a)):
            procs[name] = start(host, ["service", name, *run], name)
        times: dict[str, tuple[float, float]] = {}
        watch = HostWatch().start()  # the host's stalls, told from the faults' effects
        try:
            plant_log = tmp / "plant.log"
            deadline = time.monotonic() + 120
            while not is_stepping(plant_log):
                assert time.monotonic() < deadline, "the split run did not start"
                assert procs["plant"].poll() is None, plant_log.read_text()
                time.sleep(0.05)
            t0 = time.time()
            for f in FAULTS:
                time.sleep(max(0.0, t0 + f.at - time.time()))
                _inject(net, relay, f, True)
                start_t = time.time()
                time.sleep(max(0.0, t0 + f.at + f.length - time.time()))
                _inject(net, relay, f, False)
                times[f.name] = (start_t, time.time())
            time.sleep(max(0.0, t0 + END_S + CATCH_UP_S - time.time()))
        finally:
            watch.stop()
            for name in ("plant", "explorer", "learner", "recorder", "router"):
                procs[name].terminate()
                try:
                    procs[name].wait(30)
                except subprocess.TimeoutExpired:
                    procs[name].kill()
                    procs[name].wait()
            relay.close()
            for f in logs.values():
                f.close()
    codes = {n: p.returncode for n, p in procs.items()}
    return tmp, root / "rec" / "split1.mcap", t0, times, codes, relay, watch


def test_the_split_runs_through_every_fault_and_stops_cleanly(split_run):
    tmp, rec, _t0, _times, codes, relay, _watch = split_run
    logs = {n: (tmp / f"{n}.log").read_text() for n in codes}
    assert codes == {n: 0 for n in codes}, {n: logs[n][-2000:] for n in codes}
    assert relay.chunks > 0 and relay.lost > 0  # the loss fault held some chunks back
    assert rec.exists()


def test_control_on_host_a_does_not_depend_on_host_b(split_run, figures):
    """Per fault: deadlines missed on host A, the explorer's weights age, the catch-up, and
    transitions lost from the learner's database; printed as the docs' table."""
    tmp, rec, _t0, times, _codes, _relay, watch = split_run
    msgs: dict[str, list] = {}
    for topic, m in iter_messages(rec):
        msgs.setdefault(topic, []).append(m)
    states, actions = msgs["plant/state"], msgs["explorer/action"]
    published = {w.version: w.wall_time for w in msgs["learner/weights"]}  # realtime: all
    plant_log = (tmp / "plant.log").read_text()
    steps, misses = map(int, re.search(r"(\d+) steps, (\d+) deadline misses", plant_log).groups())
    stored = {t.seq for t in read_transitions(store_dir_of(rec) / TRANSITIONS)}
    trs = msgs["explorer/transition"]
    sent = max(t.seq for t in trs) + 1  # the explorer's count, from its last recorded seq
    state_seqs = {s.seq for s in states}
    rows = []
    for name, (a, b) in times.items():
        # The age of the weights each recorded action was drawn with (its version's publish
        # time on host B); none is recorded while the link is down, the first ones after show it.
        ages = [(x.wall_time, x.wall_time - published[x.weights_version]) for x in actions
                if a <= x.wall_time <= b + 5.0 and x.weights_version in published]
        fresh = [t for t, age in ages if t > b and age < 0.5]
        before = [s for s in states if s.wall_time < a]
        after = [s for s in states if s.wall_time > b + 1.0]
        missed = after[0].deadline_misses - before[-1].deadline_misses
        lost = [q for q in range(before[-1].seq, after[0].seq) if q not in stored]
        unrecorded = [q for q in range(before[-1].seq, after[0].seq) if q not in state_seqs]
        rows.append((name, missed, max(age for _t, age in ages),
                     (fresh[0] - b) if fresh else float("nan"), len(lost), len(unrecorded)))
    table = [f"{steps} states on host A, {misses} deadline misses in all; the learner's "
             f"database holds {len(stored)} of the {sent} transitions sent (the recording "
             f"{len(trs)})",
             "| fault | deadlines missed on A | weights age, at most | weights fresh again "
             "(< 0.5 s old) after the fault's end | transitions lost from the learner's database "
             "| states not recorded on B |",
             "|---|---|---|---|---|---|"]
    table += [f"| {r[0]} | {r[1]} | {r[2]:.2f} s | {r[3]:.2f} s | {r[4]} | {r[5]} |"
              for r in rows]
    for who, what in (("learner", "store: "), ("recorder", "file: ")):  # the fsync bound
        line = next(ln for ln in (tmp / f"{who}.log").read_text().splitlines() if what in ln)
        table.append(f"{who} {line.split(what, 1)[1]}")
    figures("\n".join(table))
    # Control must not depend on host B: no miss of ours. A miss the host's stalls explain
    # (tests/hoststalls.py) is the host's; a miss in a state host B did not record cannot be
    # set against them, so every miss must be in the recording.
    ours = host_or_ours(states, watch, figures, skip=False)
    assert sum(s.action_missed for s in states) == misses, plant_log[-1500:]
    assert not ours.any(), plant_log[-1500:]
    assert sent - len(stored) == 0, f"{sent - len(stored)} transitions never reached the learner"
    # Per fault: nothing lost (its misses, all recorded, are the host's by the check above).
    assert all(r[4] == 0 for r in rows), rows
    # The recorder asked the explorer too: the file has every transition the learner learned.
    assert sorted(t.seq for t in trs) == sorted(stored)


def test_the_embedded_default_refuses_another_host(tmp_path):
    """The embedded mesh (the default, no config files) listens on loopback only: from another
    network namespace, its ports refuse a connection; from this one they accept it."""
    import socket

    from irl.services.bus import Bus
    from tests.conftest import launch_config

    cfg = launch_config(tmp_path, "lo1")
    assert cfg.zenoh.host == "127.0.0.1" and cfg.zenoh.config_dir is None
    bus = Bus(cfg, "recorder")  # listens on the recorder's port of the block
    port = cfg.zenoh.base_port
    probe = ("import socket, sys\n"
             "try:\n"
             "    socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=3).close()\n"
             "    print('connected')\n"
             "except OSError as e:\n"
             "    print(type(e).__name__)")
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=3):
            pass  # this host: accepted
        with netns.TwoHosts() as net:
            # Host B reaches this namespace at its veth's far end, b.peer.
            out = subprocess.run(net.b.cmd([sys.executable, "-c", probe, net.b.peer, str(port)]),
                                 capture_output=True, text=True, timeout=30).stdout.strip()
            assert out == "ConnectionRefusedError", out
            # ... and the probe itself can connect there: a listener on b.peer accepts it.
            with socket.create_server((net.b.peer, 0)) as srv:
                out = subprocess.run(
                    net.b.cmd([sys.executable, "-c", probe, net.b.peer,
                               str(srv.getsockname()[1])]),
                    capture_output=True, text=True, timeout=30).stdout.strip()
            assert out == "connected", out
    finally:
        bus.close()
