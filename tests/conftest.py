from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import tempfile
from pathlib import Path

import pytest

from irl.core.config import RunConfig
from irl.tools.profiles import build_config


def free_port_block(n: int = 5) -> int:
    """A base port with n consecutive free loopback ports (launches in one session differ),
    below the kernel's ephemeral range: a port found free there stays free until a listener
    takes it, whereas in the range any outgoing connection may be given it meanwhile (a CI run
    once failed so: "Address already in use" on a port of the block)."""
    import random

    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            ephemeral = int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        ephemeral = 32768  # Linux's default
    for _ in range(200):
        base = random.randint(10000, max(10001, ephemeral - n - 1))
        socks = []
        try:
            for i in range(n):
                s = socket.socket()
                s.bind(("127.0.0.1", base + i))
                socks.append(s)
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block")


def launch_config(tmp: Path, run_id: str, **overrides) -> RunConfig:
    o = {"run_id": run_id, "recordings_dir": str(tmp), "zenoh.base_port": free_port_block()}
    o.update(overrides)
    profile = o.pop("profile", "cartpole-irawc")
    return build_config(profile, o)


@pytest.fixture(scope="session")
def lockstep_recording(tmp_path_factory):
    """One short four-process lockstep IRAWC run, shared by the pipeline and replay tests."""
    from irl.services.launcher import launch

    tmp = tmp_path_factory.mktemp("lockstep")
    cfg = launch_config(tmp, "lock1", **{"stop.trials": 6, "seed": 7})
    res = launch(cfg, quiet=True)
    return cfg, res


_LOCKS = Path(tempfile.gettempdir()) / f"irl-tests-{os.getuid()}"


@pytest.fixture(autouse=True)
def _wall_clock_tests_run_alone(request):
    """Under pytest-xdist (the README runs ``-n 2``), a ``realtime`` test runs with no other
    test beside it, so its deadlines meet an otherwise idle machine as in a serial run
    (``beside_the_others``)."""
    with beside_the_others(alone=request.node.get_closest_marker("realtime") is not None):
        yield


@contextlib.contextmanager
def beside_the_others(alone: bool):
    """A readers-writer lock over two files: every test holds ``main`` shared, a realtime test
    holds it exclusive. A realtime test first takes ``gate`` exclusive, which every other test
    must pass (shared, at once released) to start, so the other worker cannot keep ``main``
    busy test after test while the realtime one waits. flock locks go with their process: a
    killed worker leaves none behind. Without xdist it costs nothing.

    A fixture wider than a test that runs the wall clock itself (tests/test_netns.py's run)
    takes it around that run: the autouse lock comes after such fixtures, and without this a
    realtime test on the other worker ran beside it (both missed deadlines)."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        yield
        return
    kind = fcntl.LOCK_EX if alone else fcntl.LOCK_SH
    _LOCKS.mkdir(exist_ok=True)
    with open(_LOCKS / "gate", "a") as gate, open(_LOCKS / "main", "a") as main:
        fcntl.flock(gate, kind)
        fcntl.flock(main, kind)
        if not alone:
            fcntl.flock(gate, fcntl.LOCK_UN)
        yield


# -- figures: what a test measured, printed in the run's summary -----------------------------
# A test that measures (the fault and namespace tests) hands its table to ``figures``; the lines
# are shown at the end of the run, under xdist too (each worker appends to one file that the
# controlling process, which set its path before the workers started, prints), so a quiet CI
# log still reports them.
FIGURES_ENV = "IRL_TEST_FIGURES"


def pytest_configure(config) -> None:
    if FIGURES_ENV not in os.environ:  # the controlling process (or a run without xdist)
        fd, path = tempfile.mkstemp(prefix="irl-figures-", suffix=".txt")
        os.close(fd)
        os.environ[FIGURES_ENV] = path
        config._irl_figures = path


def pytest_terminal_summary(terminalreporter, config) -> None:
    path = getattr(config, "_irl_figures", None)
    if path is None:
        return
    text = Path(path).read_text()
    os.unlink(path)
    if text:
        terminalreporter.section("figures measured")
        for line in text.rstrip("\n").splitlines():
            terminalreporter.write_line(line)


@pytest.fixture
def figures(request):
    """``figures(text)``: lines for the run's summary, under this test's name."""
    def add(text: str) -> None:
        print(text)
        with open(os.environ[FIGURES_ENV], "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            f.write(f"{request.node.nodeid}:\n" + "".join(
                f"  {line}\n" for line in text.strip("\n").splitlines()))
    return add
