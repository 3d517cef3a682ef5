"""Hosts on one machine, as Linux network namespaces, with links that can be cut and healed.

Host ``a`` is this (the root) namespace: the operator, the world and the base station run
there.  Every other host is a namespace of its own (``ip netns add``) joined to ``a`` by a
veth pair on a /30 of its own (``10.213.<i>.1`` on ``a``'s side, ``.2`` in the namespace).
Each host runs its own Zenoh router, connected router-to-router to ``a``'s, and its agents
connect to their host's router on the namespace's 127.0.0.1 — the README's multi-machine
deployment, with the machines made here.  :meth:`Hosts.cut` takes a host's link down
(``ip link set … down`` on ``a``'s end), :meth:`Hosts.heal` brings it up again.

Needs root and iproute2's ``ip``: :func:`unavailable` says what is missing.  Everything is
made under a name unique to the :meth:`Hosts.create` call and removed by
:meth:`Hosts.close` (deleting a namespace deletes its end of the veth, and with it ``a``'s
end; a cut link is healed first, so that the namespace's dead sockets are answered and it
goes at once).  Traffic only ever goes
between namespaces made here.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import signal
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field

SUBNET = "10.213"  # 10.213.<i>.0/30 per host; i = 1, 2, …


class NetnsError(RuntimeError):
    """A namespace or link could not be made or changed; the message has ``ip``'s words."""


def unavailable() -> str | None:
    """Why hosts cannot be made here (``None``: they can)."""
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root (run as root, as CI does)"
    probe = f"fcprobe{os.getpid() % 100000}"
    try:
        _ip("netns", "add", probe)
    except NetnsError as exc:
        return f"cannot create a network namespace: {exc}"
    _ip("netns", "delete", probe, check=False)
    return None


_SERIAL = itertools.count()  # Hosts.create calls in this process


def _base36(n: int) -> str:
    digits = "0123456789abcdefghijklmnopqrstuvwxyz"
    out = ""
    while True:
        n, r = divmod(n, 36)
        out = digits[r] + out
        if n == 0:
            return out


def _ip(*args: str, check: bool = True) -> str:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if check and proc.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {proc.stderr.strip() or proc.returncode}")
    return proc.stdout


@dataclass(frozen=True, slots=True)
class Host:
    name: str
    netns: str | None  # None: the root namespace (host "a")
    address: str  # where host a's router is reached from this host (a's side of the link)
    veth: str = ""  # a's end of the link to this host

    def prefix(self) -> list[str]:
        """What runs a command on this host."""
        return [] if self.netns is None else ["ip", "netns", "exec", self.netns]


@dataclass(slots=True)
class Hosts:
    """Host ``a`` (this namespace) and the namespaces made for the others."""

    hosts: dict[str, Host] = field(default_factory=dict)
    cut_now: set[str] = field(default_factory=set)

    @classmethod
    def create(cls, names: Sequence[str], tag: str | None = None) -> Hosts:
        """Host ``a`` plus one namespace per other name (``a`` is implied)."""
        # Unique per call, not only per process: a namespace deleted while its link was cut
        # can outlive its deletion by minutes (orphaned TCP sockets in it still retransmit
        # their FINs, and hold it), and a chaos run's next hosts, made by the same process
        # under the same names, failed with "File exists".
        tag = tag or _base36(os.getpid()) + _base36(next(_SERIAL) % 1296).rjust(2, "0")
        out = cls({"a": Host("a", None, "127.0.0.1")})
        others = [n for n in dict.fromkeys(names) if n != "a"]
        taken = {int(m) for m in re.findall(rf"inet {SUBNET}\.(\d+)\.", _ip("-o", "-4", "addr"))}
        free = [i for i in range(1, 255) if i not in taken]
        if len(others) > len(free):
            raise ValueError(f"{len(others)} hosts, but only {len(free)} free {SUBNET}.x.0/30")
        try:
            for i, name in zip(free, others, strict=False):
                if not name.isalnum() or len(name) > 4:
                    raise ValueError(f"host names are 1-4 letters or digits, got {name!r}")
                ns, root_end, ns_end = f"fc{tag}{name}", f"fc{tag}{name}a", f"fc{tag}{name}n"
                _ip("netns", "add", ns)
                out.hosts[name] = Host(name, ns, f"{SUBNET}.{i}.1", root_end)
                _ip("link", "add", root_end, "type", "veth", "peer", "name", ns_end)
                _ip("link", "set", ns_end, "netns", ns)
                _ip("addr", "add", f"{SUBNET}.{i}.1/30", "dev", root_end)
                _ip("-n", ns, "addr", "add", f"{SUBNET}.{i}.2/30", "dev", ns_end)
                _ip("link", "set", root_end, "up")
                _ip("-n", ns, "link", "set", ns_end, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except (NetnsError, ValueError):
            out.close()
            raise
        return out

    def __getitem__(self, name: str) -> Host:
        try:
            return self.hosts[name]
        except KeyError:
            raise KeyError(f"no host {name!r} (hosts: {', '.join(self.hosts)})") from None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.hosts)

    def cut(self, name: str) -> None:
        """Take host ``name``'s link to ``a`` down: nothing crosses it until :meth:`heal`."""
        self._link(name, up=False)

    def heal(self, name: str) -> None:
        self._link(name, up=True)

    def _link(self, name: str, *, up: bool) -> None:
        host = self[name]
        if host.netns is None:
            raise ValueError("host a is where the others are linked to: cut or heal another")
        _ip("link", "set", host.veth, "up" if up else "down")
        (self.cut_now.discard if up else self.cut_now.add)(name)

    def close(self) -> None:
        """Kill what still runs on the hosts made here and delete their namespaces (and so
        every link: a namespace some process still holds would keep its link alive)."""
        for host in self.hosts.values():
            if host.netns is not None:
                if host.name in self.cut_now:  # heal first: its dead sockets' FINs are
                    _ip("link", "set", host.veth, "up", check=False)  # answered, and go
                for pid in _ip("netns", "pids", host.netns, check=False).split():
                    try:
                        os.kill(int(pid), signal.SIGKILL)
                    except (ProcessLookupError, ValueError):
                        pass
                _ip("netns", "delete", host.netns, check=False)
        self.hosts = {k: v for k, v in self.hosts.items() if v.netns is None}
        self.cut_now.clear()

    def __enter__(self) -> Hosts:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
