"""The deployment configs of deploy/zenoh/, each run: a Python-hosted router with every process
as its client, TLS with mutual authentication, access control by certificate common name,
per-process config files, and run ids keeping runs apart on one bus.

The configs are the files in deploy/zenoh/ with only the port (7447) and the certificate
directory replaced, and the certificates are made by deploy/zenoh/make-certs.sh in tmp_path.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from irl.core.config import ConfigError
from irl.core.runner import run_lockstep
from irl.messages import PROCESSES, TOPICS, PlantState
from irl.services.bus import (
    Bus,
    Inbox,
    check_zenoh_configs,
    mesh_peers,
    zenoh_config,
    zenoh_config_source,
)
from irl.services.launcher import launch
from irl.services.recordings import iter_messages
from irl.tools.profiles import build_config
from irl.tools.router import router_config
from tests.conftest import free_port_block, launch_config
from tests.test_pipeline import _Msg, as_tuples, transitions

ROOT = Path(__file__).resolve().parent.parent
DEPLOY = ROOT / "deploy" / "zenoh"
CERTS_IN_FILES = "deploy/zenoh/tls/certs"
SERVICES = {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}


def make_certs(out: Path, *names: str) -> Path:
    subprocess.run(["sh", str(DEPLOY / "make-certs.sh"), str(out), *names], check=True,
                   capture_output=True, timeout=60)
    return out


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    return make_certs(tmp_path_factory.mktemp("certs"))


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory) -> Path:
    """A second CA with certificates of the same common names: not ours."""
    return make_certs(tmp_path_factory.mktemp("other-ca"))


def deploy_copy(tmp: Path, port: int, certs: Path | None = None) -> Path:
    """deploy/zenoh/ in tmp, on ``port`` instead of 7447 and with ``certs``."""
    out = tmp / "zenoh"
    for src in [*DEPLOY.glob("*.json5"), *DEPLOY.glob("tls/*.json5")]:
        dst = out / src.relative_to(DEPLOY)
        dst.parent.mkdir(parents=True, exist_ok=True)
        text = src.read_text().replace(":7447", f":{port}")
        if certs is not None:
            text = text.replace(CERTS_IN_FILES, str(certs))
        dst.write_text(text)
    return out


@contextlib.contextmanager
def router_process(config: Path, cwd: Path | None = None):
    """``irl router --config config`` until the with-block ends."""
    proc = subprocess.Popen([sys.executable, "-m", "irl.tools", "router", "--config", str(config)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd)
    try:
        line = proc.stdout.readline()
        assert "listening on" in line, line + proc.stdout.read()
        yield proc
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0 and "router stopped" in out, out


def open_client(path: Path, **tls) -> zenoh.Session:
    """A session from a client config, with some TLS settings replaced (None: removed)."""
    conf = zenoh.Config.from_file(str(path))
    for k, v in tls.items():
        conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    return zenoh.open(conf)


def put_once_matched(session: zenoh.Session, key: str, payload: bytes,
                     timeout: float = 10.0) -> None:
    """One ``put`` of ``key``, once a subscriber to it is known on the session's side: a put
    issued before the subscription has propagated through the router is dropped by design, and
    a test that puts right after opening its sessions races that propagation."""
    pub = session.declare_publisher(key)
    deadline = time.monotonic() + timeout
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)
    pub.put(payload)
    pub.undeclare()


class Collect:
    def __init__(self, session: zenoh.Session, expr: str) -> None:
        self.keys: list[str] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(expr, self._cb)

    def _cb(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.keys.append(str(sample.key_expr))

    def wait_for(self, key: str, timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if key in self.keys:
                return True
            time.sleep(0.02)
        return False


# -- per-process configs ---------------------------------------------------------------------
def test_per_process_config_selection(tmp_path):
    d = tmp_path / "z"
    d.mkdir()
    for p in ("plant", "explorer"):
        (d / f"{p}.json5").write_text('{mode: "client"}')
    one = tmp_path / "all.json5"
    one.write_text('{mode: "peer"}')
    special = tmp_path / "special.json5"
    special.write_text('{mode: "client"}')
    cfg = build_config("cartpole-irawc", {
        "zenoh.config_dir": str(d), "zenoh.config_file": str(one),
        "zenoh.configs.explorer": str(special)})
    assert zenoh_config_source(cfg, "plant") == ("zenoh.config_dir", str(d / "plant.json5"))
    assert zenoh_config_source(cfg, "explorer") == ("zenoh.configs.explorer", str(special))
    assert zenoh_config_source(cfg, "learner") == ("zenoh.config_file", str(one))
    check_zenoh_configs(cfg)
    assert zenoh_config(cfg, "plant").get_json("mode") == '"client"'
    assert zenoh_config(cfg, "learner").get_json("mode") == '"peer"'
    default = build_config("cartpole-irawc")
    assert zenoh_config_source(default, "plant") is None  # the embedded default, unchanged
    assert json.loads(zenoh_config(default, "plant").get_json("connect/endpoints"))


def test_missing_or_bad_config_files_stop_before_anything_starts(tmp_path):
    d = tmp_path / "z"
    d.mkdir()
    (d / "plant.json5").write_text('{mode: "client"}')
    bad = tmp_path / "bad.json5"
    bad.write_text('{mode: "client", no_such_field: 1}')
    cases = [
        ({"zenoh.config_dir": str(d)}, "zenoh.config_dir"),  # no learner.json5, no fallback
        ({"zenoh.config_dir": str(tmp_path / "nope")}, "zenoh.config_dir"),
        ({"zenoh.configs.learner": str(tmp_path / "nope.json5")}, "zenoh.configs.learner"),
        ({"zenoh.configs.plant": str(bad)}, "zenoh.configs.plant"),
        ({"zenoh.config_file": str(bad)}, "zenoh.config_file"),
    ]
    for overrides, field in cases:
        cfg = build_config("cartpole-irawc", {**overrides, "recordings_dir": str(tmp_path / "r")})
        with pytest.raises(ConfigError) as e:
            launch(cfg, quiet=True)
        assert str(e.value).startswith(f"config field {field}:") and "\n" not in str(e.value)
    assert not (tmp_path / "r").exists()  # nothing written, nothing started
    with pytest.raises(ConfigError, match=r"config field zenoh\.configs\.bogus"):
        build_config("cartpole-irawc", {"zenoh.configs.bogus": str(bad)})
    r = subprocess.run(
        [sys.executable, "-m", "irl.tools", "launch", "--set", f"zenoh.configs.plant={bad}",
         "--recordings", str(tmp_path / "r")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "zenoh.configs.plant" in r.stderr and not (tmp_path / "r").exists()
    # irl router: its file in router mode, optionally on other endpoints; a peer file refused
    conf = router_config(str(DEPLOY / "router.json5"), ["tcp/127.0.0.1:7999"])
    assert conf.get_json("mode") == '"router"'
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7999"]
    with pytest.raises(ConfigError, match="a router needs"):
        router_config(str(DEPLOY / "embedded.json5"))
    r = subprocess.run([sys.executable, "-m", "irl.tools", "router", "--config", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--config" in r.stderr, r.stderr


# -- a router, every process its client ------------------------------------------------------
def test_run_through_a_router_equals_the_embedded_default(tmp_path):
    """Same transitions as the in-process run, which test_pipeline shows the embedded default
    gives for a seed (one launch fewer here)."""
    port = free_port_block(1)
    z = deploy_copy(tmp_path, port)
    cfg = launch_config(tmp_path, "viarouter", profile="cartpole-rawc", **{
        "stop.trials": 3, "seed": 7, "zenoh.config_file": str(z / "client.json5")})
    assert zenoh_config(cfg, "plant").get_json("mode") == '"client"'
    with router_process(z / "router.json5"):
        res = launch(cfg, quiet=True)
    assert res.exit_codes == SERVICES and res.trials == 3
    got = as_tuples(transitions(res.recording))
    assert got == as_tuples([_Msg(t) for t in run_lockstep(cfg, keep_transitions=True).transitions])


@pytest.mark.parametrize("late_explorer", [False, True], ids=["together", "late-explorer"])
def test_the_across_hosts_recipe(tmp_path, late_explorer):
    """README "Across hosts", on one host: make-certs.sh into the default place, the TLS
    router with access control, and one `irl service` per process, each with the run options
    and config_dir (a certificate and config file of its own), run from a directory laid out
    as the repository (the files' certificate paths are relative to it). The access control
    lets every legitimate message through: all channels are recorded, the run is the core's."""
    port = free_port_block(1)
    root = tmp_path / "checkout"
    deploy_copy(root / "deploy", port).rename(root / "deploy" / "zenoh")
    make_certs(root / CERTS_IN_FILES)
    run = ["--profile", "cartpole-rawc", "--run-id", "hosts1", "--trials", "2", "--seed", "3",
           "--recordings", "rec", "--set", "zenoh.config_dir=deploy/zenoh/tls"]

    def service(name):
        return subprocess.Popen([sys.executable, "-m", "irl.tools", "service", name, *run],
                                cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)

    with router_process(Path("deploy/zenoh/tls/router.json5"), cwd=root):
        procs = {p: service(p) for p in ("recorder", "learner")}
        if late_explorer:
            # The learner's first weights go out before the explorer subscribes: it must ask
            # the learner's queryable for them (Bus.get_latest), through the router's access
            # control. Before the router allowed declare_queryable this never came up, and
            # the plant gave up after its 60 s: the across-hosts test's intermittent failure
            # (it happened whenever the learner beat the explorer to it).
            text = (root / "deploy/zenoh/tls/launcher.json5").read_text()
            sub = zenoh.open(zenoh.Config.from_json5(  # its certificates, from here
                text.replace(CERTS_IN_FILES, str(root / CERTS_IN_FILES))))
            got = threading.Event()
            sub.declare_subscriber("irl/hosts1/learner/weights", lambda _s: got.set())
            assert got.wait(90), "the learner published no weights"
            sub.close()
        procs |= {p: service(p) for p in ("explorer", "plant")}
        try:
            rc = procs["plant"].wait(120)
        finally:
            for p in ("explorer", "learner", "recorder"):  # Ctrl-C on the other host
                procs[p].terminate()
                procs[p].wait(30)
        if rc != 0:
            for p, q in procs.items():
                print("=====", p, q.stderr.read()[-3000:])
        assert rc == 0
    assert {p: q.returncode for p, q in procs.items()} == SERVICES
    rec = root / "rec" / "hosts1.mcap"
    # every channel but the launcher's (no launcher here: one process per command)
    recorded = {topic for topic, _m in iter_messages(rec)}
    assert recorded == {t for t in TOPICS if not t.startswith("launcher/")}
    cfg = build_config("cartpole-rawc", {"run_id": "hosts1", "stop.trials": 2, "seed": 3})
    assert as_tuples(transitions(rec)) == as_tuples(
        [_Msg(t) for t in run_lockstep(cfg, keep_transitions=True).transitions])


# -- TLS, mutual authentication, access control (sessions in this process) -----------------
@pytest.fixture
def tls_router(tmp_path, certs):
    port = free_port_block(1)
    z = deploy_copy(tmp_path, port, certs)
    router = zenoh.open(router_config(str(z / "tls" / "router.json5")))
    yield z / "tls", router
    router.close()


def test_mtls_admits_only_certificates_of_our_ca(tls_router, certs, other_ca):
    d, _router = tls_router
    recorder = open_client(d / "recorder.json5")
    seen = Collect(recorder, "irl/**")
    plant = open_client(d / "plant.json5")
    put_once_matched(plant, "irl/m/plant/state", b"{}")
    assert seen.wait_for("irl/m/plant/state")  # a certified client gets through
    refused = {
        "no certificate": dict(enable_mtls=False, connect_private_key=None,
                               connect_certificate=None),
        "another CA's certificate": dict(connect_private_key=str(other_ca / "plant.key"),
                                         connect_certificate=str(other_ca / "plant.pem")),
        "trusting another CA": dict(root_ca_certificate=str(other_ca / "ca.pem")),
    }
    for why, tls in refused.items():
        conf = zenoh.Config.from_file(str(d / "plant.json5"))
        conf.insert_json5("connect/timeout_ms", "1500")  # the file's 30 s, retrying, is slow
        for k, v in tls.items():
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
        with pytest.raises(zenoh.ZError):  # open fails: no session that silently gets nothing
            zenoh.open(conf).close()
        assert seen.keys == ["irl/m/plant/state"], why
    plain = zenoh.Config.from_file(str(d / "plant.json5"))  # TCP to the TLS-only listener
    ep = json.loads(plain.get_json("connect/endpoints"))[0].replace("tls/", "tcp/")
    plain.insert_json5("connect/endpoints", json.dumps([ep]))
    plain.insert_json5("transport/link/protocols", '["tcp", "tls"]')
    plain.insert_json5("connect/timeout_ms", "1500")
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain).close()
    for s in (plant, recorder):
        s.close()


def test_access_control_lets_each_process_publish_only_its_own_topics(tls_router):
    d, router = tls_router
    at_router = Collect(router, "irl/**")  # a subscriber on the router's side
    sessions = {p: open_client(d / f"{p}.json5")
                for p in ("recorder", "explorer", "plant", "launcher")}
    at_recorder = Collect(sessions["recorder"], "irl/**")
    at_explorer = Collect(sessions["explorer"], "irl/a/**")
    time.sleep(0.3)  # subscriptions reach the router
    plant = sessions["plant"]
    forged = ["irl/a/explorer/action", "irl/a/learner/weights", "irl/a/recorder/meta"]
    for k in forged:
        plant.put(k, b"forged by the plant")
    plant.put("irl/a/plant/state", b"{}")
    sessions["explorer"].put("irl/a/explorer/transition", b"{}")  # its own: allowed
    sessions["explorer"].put("irl/a/plant/state", b"forged by the explorer")
    sessions["launcher"].put("irl/a/plant/trial", b"forged by the launcher")  # it only listens
    forged.append("irl/a/plant/trial")
    for c in (at_router, at_recorder, at_explorer):
        assert c.wait_for("irl/a/plant/state")
    assert at_recorder.wait_for("irl/a/explorer/transition")
    assert at_router.wait_for("irl/a/explorer/transition")
    time.sleep(0.5)  # time for anything forged to have arrived, too
    for c in (at_router, at_recorder, at_explorer):
        assert not set(forged) & set(c.keys)
    assert at_recorder.keys.count("irl/a/plant/state") == 1  # the explorer's forgery: dropped
    for s in sessions.values():
        s.close()


def test_without_access_control_the_forgery_would_arrive(tmp_path, certs):
    """The control experiment: the same router minus access_control delivers the plant's
    forged action, so the blocking above is the ACL's doing."""
    port = free_port_block(1)
    z = deploy_copy(tmp_path, port, certs) / "tls"
    conf = router_config(str(z / "router.json5"))
    conf.insert_json5("access_control/enabled", "false")
    router = zenoh.open(conf)
    try:
        explorer, plant = open_client(z / "explorer.json5"), open_client(z / "plant.json5")
        got = Collect(explorer, "irl/**")
        time.sleep(0.3)
        plant.put("irl/a/explorer/action", b"forged")
        assert got.wait_for("irl/a/explorer/action")
        explorer.close()
        plant.close()
    finally:
        router.close()


# -- runs apart on one bus -------------------------------------------------------------------
def test_two_runs_on_one_bus_stay_apart(tmp_path):
    port = free_port_block(1)
    z = deploy_copy(tmp_path, port)
    router = zenoh.open(router_config(str(z / "router.json5")))
    client = {"zenoh.config_file": str(z / "client.json5")}
    buses = {r: Bus(build_config("cartpole-irawc", {**client, "run_id": r}), "plant")
             for r in ("runA", "runB")}
    try:
        inbox = {r: b.subscribe("plant/state") for r, b in buses.items()}
        everything = {r: b.subscribe("**") for r, b in buses.items()}
        time.sleep(0.3)
        fields = dict(x=[0.0, 0.0, 0.0, 0.0], reward=0.0, trial=0, step=0, trial_step=0)
        for b in buses.values():
            for _ in range(3):
                b.publish("plant/state", 0.0, **fields)
        for r in buses:
            msgs = [inbox[r].get(PlantState, r, timeout=2.0) for _ in range(3)]
            assert [m.run_id for m in msgs] == [r] * 3
            assert inbox[r].get_raw(0.3) is None  # and nothing of the other run
            keys = set()
            while (item := everything[r].get_raw(0.1)) is not None:
                keys.add(item[0])
            assert keys == {f"irl/{r}/plant/state"}
        # a message of run B that reached run A's inbox anyway is rejected by its run id
        stray = Inbox()
        payload = PlantState(run_id="runB", seq=0, plant_time=0.0, wall_time=0.0,
                             **fields).model_dump_json().encode()
        stray.q.put(("irl/runA/plant/state", payload, TOPICS["plant/state"].encoding))
        assert stray.get(PlantState, "runA", timeout=0) is None
        assert stray.rejected["wrong run id"] == 1
    finally:
        for b in buses.values():
            b.close()
        router.close()


def test_the_embedded_mesh_links_every_pair_but_the_plant_and_the_learner(tmp_path):
    """The plant and the learner exchange nothing, so the embedded default gives them no link
    (``bus.UNLINKED``): a restarting learner never reaches the plant's Zenoh runtime. Every
    other pair is linked, and with gossip off nothing links the two behind our back."""
    cfg = launch_config(tmp_path, "mesh1")
    buses = {p: Bus(cfg, p) for p in PROCESSES}
    try:
        zid = {p: str(b.session.info.zid()) for p, b in buses.items()}
        t_end = time.monotonic() + 5.0
        links = {}
        while time.monotonic() < t_end:
            links = {p: {str(z) for z in b.session.info.peers_zid()} for p, b in buses.items()}
            if all(links[p] >= {zid[q] for q in mesh_peers(p)} for p in PROCESSES):
                break
            time.sleep(0.1)
        time.sleep(1.0)  # time for a link that should not be there to appear
        links = {p: {str(z) for z in b.session.info.peers_zid()} for p, b in buses.items()}
        for p in PROCESSES:
            assert links[p] == {zid[q] for q in mesh_peers(p)}, p
        assert zid["learner"] not in links["plant"] and zid["plant"] not in links["learner"]
        assert set(mesh_peers("plant")) == {"recorder", "explorer", "launcher"}
    finally:
        for b in buses.values():
            b.close()


def test_the_plants_config_file_is_the_embedded_default():
    """``deploy/zenoh/embedded.json5`` shows an external plant what the launcher gives ours."""
    cfg = build_config("cartpole-irawc", {"zenoh.base_port": 7447})
    ours, shown = zenoh_config(cfg, "plant"), zenoh.Config.from_file(DEPLOY / "embedded.json5")
    for field in ("mode", "listen/endpoints", "connect/endpoints", "connect/retry",
                  "scouting/multicast/enabled", "scouting/gossip/enabled"):
        assert json.loads(shown.get_json(field)) == json.loads(ours.get_json(field)), field
