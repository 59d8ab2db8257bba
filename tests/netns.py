"""Two hosts on one machine: network namespaces joined through a relay that can cut, delay
and stall the link between them (``tests/test_netns.py``, docs/reliability.md).

Host A (namespace ``irla<tag>``) and host B (``irlb<tag>``) each have only a loopback and one
veth to the machine's own namespace, where the test runs::

    host A (10.231.k.2)            this namespace             host B (10.231.k+1.2)
    router :port <--veth-- 10.231.k.1  relay  10.231.k+1.1 <--veth-- learner, recorder
    plant, explorer (over A's loopback to the router)

Nothing routes between the two veths (the machine's forwarding is not needed), so everything
host B sends host A goes through the relay: a TCP proxy in this process that listens on B's
side and connects to the router on A's. The kernel here has no ``netem``, so the relay is the
link's faults:

- **delay**: each chunk read from one side is written to the other ``delay_s`` after it came,
  in order;
- **loss**: TCP does not lose bytes, it retransmits them: a segment lost on the wire reaches
  the other side one retransmission time-out (``rto_s``, Linux's minimum 0.2 s) late, and
  everything behind it waits (head-of-line blocking). So each chunk is "lost" with probability
  ``loss``: it and what follows it are held ``rto_s`` longer;
- **link down** is the kernel's own: ``ip link set <B's veth> down`` on this side, so B's
  packets go nowhere and TCP's own retransmissions and time-outs (and Zenoh's lease) decide
  what survives.

Needs root and ``ip`` (``available`` says why not)."""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import socket
import subprocess
import threading
import time
from collections import deque
from dataclasses import dataclass


def available() -> str | None:
    """None if namespaces can be made here, else why not (a skip reason)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    probe = f"irlprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot make a network namespace: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", "netns", "exec", ns, "ip", *args] if ns else ["ip", *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {r.stderr.strip()}")


@dataclass
class Host:
    ns: str
    addr: str  # its veth's address
    peer: str  # the machine's end of that veth, the address it reaches us by
    veth_out: str  # the machine's end's name (set down to cut the host off)

    def cmd(self, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns, *argv]


class TwoHosts:
    """``with TwoHosts() as net:`` two namespaces A and B as above, removed at the end."""

    def __init__(self, tag: str | None = None) -> None:
        tag = tag or f"{os.getpid() % 10000}{random.randint(0, 99)}"
        k = 2 * random.randint(1, 120)
        self.a = Host(f"irla{tag}", f"10.231.{k}.2", f"10.231.{k}.1", f"irlva{tag}")
        self.b = Host(f"irlb{tag}", f"10.231.{k + 1}.2", f"10.231.{k + 1}.1", f"irlvb{tag}")

    def __enter__(self) -> TwoHosts:
        try:
            for h in (self.a, self.b):
                _ip("netns", "add", h.ns)
                _ip("link", "set", "lo", "up", ns=h.ns)
                _ip("link", "add", h.veth_out, "type", "veth", "peer", "name", "eth1",
                    "netns", h.ns)
                _ip("addr", "add", f"{h.peer}/24", "dev", h.veth_out)
                _ip("link", "set", h.veth_out, "up")
                _ip("addr", "add", f"{h.addr}/24", "dev", "eth1", ns=h.ns)
                _ip("link", "set", "eth1", "up", ns=h.ns)
        except Exception:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        for h in (self.a, self.b):  # deleting a namespace deletes its veth and our end
            subprocess.run(["ip", "netns", "del", h.ns], capture_output=True)

    def link(self, host: Host, up: bool) -> None:
        """Cut ``host`` off (its veth's far end down) or connect it again."""
        _ip("link", "set", host.veth_out, "up" if up else "down")


class Relay:
    """The A-B link: a TCP proxy listening on ``listen`` and connecting each client to
    ``target``, with the faults set on it (``delay_s``, ``loss``, ``rto_s``) applied to both
    directions from the moment they are set."""

    def __init__(self, listen: tuple[str, int], target: tuple[str, int]) -> None:
        self.target = target
        self.delay_s, self.loss, self.rto_s = 0.0, 0.0, 0.2
        self.chunks = self.lost = 0
        self._rng = random.Random(1)
        self._srv = socket.create_server(listen, reuse_port=False)
        self._srv.settimeout(0.2)
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._accept, daemon=True, name="relay")]
        self._threads[0].start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                a, _ = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            try:
                b = socket.create_connection(self.target, timeout=5)
            except OSError:
                a.close()
                continue
            for s in (a, b):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                s.settimeout(None)
            for src, dst in ((a, b), (b, a)):
                q: deque[tuple[float, bytes | None]] = deque()
                cv = threading.Condition()
                for fn in (self._read, self._write):
                    t = threading.Thread(target=fn, args=(src, dst, q, cv), daemon=True)
                    t.start()
                    self._threads.append(t)

    def _read(self, src, _dst, q, cv) -> None:
        last_due = 0.0
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                data = b""
            due = time.monotonic() + self.delay_s
            if data:
                self.chunks += 1
                if self.loss and self._rng.random() < self.loss:
                    self.lost += 1
                    due += self.rto_s
            due = last_due = max(due, last_due)  # TCP delivers in order
            with cv:
                q.append((due, data or None))
                cv.notify()
            if not data:
                return

    def _write(self, src, dst, q, cv) -> None:
        while True:
            with cv:
                while not q:
                    cv.wait()
                due, data = q.popleft()
            if (left := due - time.monotonic()) > 0:
                time.sleep(left)
            if data is None:
                with contextlib.suppress(OSError):
                    dst.shutdown(socket.SHUT_WR)
                return
            try:
                dst.sendall(data)
            except OSError:
                with contextlib.suppress(OSError):
                    src.close()
                return

    def close(self) -> None:
        self._stop.set()
        self._srv.close()
