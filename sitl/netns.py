"""Hosts on one machine: Linux network namespaces, each linked to this (root) namespace by a veth pair.

    root ns:  10.R.k.1 ──veth── 10.R.k.2 :ns k (its own loopback too)

A namespace reaches nothing but its own addresses and its root-side peer: there is no route from one
host to another, so all traffic between hosts goes through whatever listens on the root side (the
link relays of sitl/relay.py: delay and loss, since this kernel has no netem qdisc).

Processes join a host with `HostNetwork.prefix(k)` (`ip netns exec NAME ...`); sockets of this process
are made inside a host with `udp_socket(k)` (setns on the calling thread only, then back), which is how
the SITL stub's vehicles, all in this process, each live on their drone's host. Everything created is
removed on `close()`, also after errors. Needs CAP_NET_ADMIN: `unavailable()` says why not.
"""

from __future__ import annotations

import contextlib
import ctypes
import ipaddress
import os
import shutil
import socket
import subprocess
from collections.abc import Iterator

CLONE_NEWNET = 0x40000000
_libc = ctypes.CDLL(None, use_errno=True)


def unavailable() -> str | None:
    """Why namespaces cannot be made here (None: they can)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    name = f"ddsmcprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create network namespaces: {r.stderr.strip() or r.returncode}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


def leftover(tag: str) -> list[str]:
    """Namespaces of the HostNetwork tagged `tag` that still exist (after close(): none)."""
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [w.split()[0] for w in out.splitlines() if w.startswith(f"ddsmc{tag}h")]


def _ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise OSError(f"ip {' '.join(args)}: {r.stderr.strip()}")


def _used_prefixes() -> set[int]:
    out = subprocess.run(["ip", "-o", "-4", "addr"], capture_output=True, text=True).stdout
    used = set()
    for line in out.splitlines():
        for word in line.split():
            if word.startswith("10.") and "/" in word:
                used.add(int(word.split(".")[1]))
    return used


def _setns(fd: int) -> None:
    if _libc.setns(fd, CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"setns: {os.strerror(err)}")


class HostNetwork:
    """`count` namespaces (hosts 1..count), named after this process so parallel runs never meet."""

    def __init__(self, count: int, tag: str | None = None) -> None:
        if not 1 <= count <= 200:
            raise ValueError("1..200 hosts")
        self.count = count
        self.tag = tag or f"{os.getpid() % 100000}"
        free = sorted(set(range(200, 250)) - _used_prefixes())
        if not free:
            raise OSError("no free 10.200-249.0.0/16 block for the hosts' links")
        self.block = free[0]
        self.names = {k: f"ddsmc{self.tag}h{k}" for k in range(1, count + 1)}
        self._made: list[int] = []
        try:
            for k in self.names:
                self._add(k)
        except BaseException:
            self.close()
            raise

    def _veth(self, k: int) -> tuple[str, str]:
        return f"dz{self.tag}r{k}", f"dz{self.tag}n{k}"

    def _add(self, k: int) -> None:
        ns, (root_if, ns_if) = self.names[k], self._veth(k)
        _ip("netns", "add", ns)
        self._made.append(k)
        _ip("link", "add", root_if, "type", "veth", "peer", "name", ns_if)
        _ip("link", "set", ns_if, "netns", ns)
        _ip("addr", "add", f"{self.root_address(k)}/24", "dev", root_if)
        _ip("link", "set", root_if, "up")
        _ip("-n", ns, "addr", "add", f"{self.address(k)}/24", "dev", ns_if)
        _ip("-n", ns, "link", "set", ns_if, "up")
        _ip("-n", ns, "link", "set", "lo", "up")

    def address(self, k: int) -> str:
        """Host k's own address (inside its namespace; the root namespace reaches it directly)."""
        return str(ipaddress.IPv4Address(f"10.{self.block}.{k}.2"))

    def root_address(self, k: int) -> str:
        """The root namespace's address on host k's link: where host k reaches the relays."""
        return str(ipaddress.IPv4Address(f"10.{self.block}.{k}.1"))

    def prefix(self, k: int) -> list[str]:
        """Command prefix that runs a process on host k."""
        return ["ip", "netns", "exec", self.names[k]]

    @contextlib.contextmanager
    def inside(self, k: int) -> Iterator[None]:
        """Sockets created in this block (on this thread) belong to host k; they stay there after it."""
        own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
        target = os.open(f"/var/run/netns/{self.names[k]}", os.O_RDONLY)
        try:
            _setns(target)
            try:
                yield
            finally:
                _setns(own)
        finally:
            os.close(target)
            os.close(own)

    def udp_socket(self, k: int) -> socket.socket:
        with self.inside(k):
            return socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def close(self) -> None:
        """Remove every namespace made (their veth ends go with them); idempotent."""
        while self._made:
            k = self._made.pop()
            subprocess.run(["ip", "netns", "del", self.names[k]], capture_output=True)

    def __enter__(self) -> HostNetwork:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
