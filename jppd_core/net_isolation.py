"""Keep opt-in services off the network (SAFETY.md rule 9), Linux only.

Ray's gRPC services (GCS, raylets, workers, the runtime-env agent) bind every interface whatever
``_node_ip_address`` says. A local Ray instance is therefore started only inside a private network
namespace whose one interface is loopback (``unshare --user --map-root-user --net``), and the
listening sockets of the started cluster are audited from ``/proc`` before any job runs.

``python -m jppd_core.net_isolation CMD...`` is the wrapper run inside the new namespace: it brings
loopback up, checks that nothing else is up, and executes ``CMD``.
"""

from __future__ import annotations

import fcntl
import ipaddress
import os
import shutil
import socket
import struct
import subprocess
import sys
from pathlib import Path

from jppd_core.errors import UserError

_SIOCGIFFLAGS = 0x8913
_SIOCSIFFLAGS = 0x8914
_IFF_UP = 0x1
_IFF_LOOPBACK = 0x8
_TCP_LISTEN = "0A"
UNSHARE = ("unshare", "--user", "--map-root-user", "--net", "--")


def _if_flags(sock: socket.socket, name: str) -> int:
    req = struct.pack("16sH", name.encode()[:15], 0)
    return struct.unpack("16sH", fcntl.ioctl(sock, _SIOCGIFFLAGS, req)[:18])[1]


def interfaces_up() -> dict[str, bool]:
    """The interfaces of this process's network namespace that are up: name -> is loopback."""
    names = [line.split(":")[0].strip() for line in Path("/proc/self/net/dev").read_text().splitlines()[2:]]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        flags = {n: _if_flags(s, n) for n in names if n}
    return {n: bool(f & _IFF_LOOPBACK) for n, f in flags.items() if f & _IFF_UP}


def loopback_only() -> bool:
    """True when every interface that is up in this namespace is a loopback interface."""
    return all(interfaces_up().values())


def bring_loopback_up() -> None:
    """Set ``lo`` up (a new network namespace starts with it down)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        flags = _if_flags(s, "lo")
        fcntl.ioctl(s, _SIOCSIFFLAGS, struct.pack("16sH", b"lo", flags | _IFF_UP))


def _decode_address(hex_addr: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """``/proc/net/tcp{,6}`` addresses: 32-bit words in host (little-endian) byte order."""
    raw = bytes.fromhex(hex_addr)
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    addr = ipaddress.ip_address(words)
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        return addr.ipv4_mapped
    return addr


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # the descriptor closed while we looked
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def listening_sockets(pid: int) -> list[tuple[str, int]]:
    """TCP sockets that process ``pid`` listens on, as (address, port), seen from its namespace.

    Returns [] for a process that exited or cannot be inspected.
    """
    try:
        inodes = _socket_inodes(pid)
        tables = [Path(f"/proc/{pid}/net/{t}").read_text().splitlines()[1:] for t in ("tcp", "tcp6")]
    except OSError:
        return []
    found = []
    for line in (row for table in tables for row in table):
        cols = line.split()
        if len(cols) > 9 and cols[3] == _TCP_LISTEN and cols[9] in inodes:
            host, port = cols[1].split(":")
            found.append((str(_decode_address(host)), int(port, 16)))
    return found


def process_tree(root: int) -> list[int]:
    """``root`` and every live descendant of it (from the parent ids in ``/proc/*/stat``)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        ppid = int(text[text.rindex(")") + 2:].split()[1])
        children.setdefault(ppid, []).append(int(stat.parent.name))
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo.extend(children.get(pid, []))
    return tree


def exposed_listeners(pids: list[int]) -> list[str]:
    """The listening sockets of ``pids`` that a host other than this one could reach.

    A loopback address is private; a wildcard address is private only while every interface that
    is up is loopback; any other address is exposed.
    """
    private_wildcard = loopback_only()
    exposed = []
    for pid in pids:
        for host, port in listening_sockets(pid):
            addr = ipaddress.ip_address(host)
            if addr.is_loopback or (addr.is_unspecified and private_wildcard):
                continue
            exposed.append(f"{_process_name(pid)} (pid {pid}) on {host}:{port}")
    return exposed


def _process_name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return "?"


def isolated_command(command: list[str]) -> list[str]:
    """``command`` wrapped to run in a new user and network namespace with loopback only.

    Raises:
        UserError: not Linux, ``unshare`` missing, or unprivileged namespaces refused here.
    """
    why = None
    if not sys.platform.startswith("linux"):
        why = f"private network namespaces need Linux (this is {sys.platform})"
    elif shutil.which("unshare") is None:
        why = "the `unshare` program (util-linux) is not installed"
    else:
        probe = subprocess.run([*UNSHARE, "true"], capture_output=True, text=True)
        if probe.returncode != 0:
            why = f"`unshare --user --net` was refused ({probe.stderr.strip() or probe.returncode})"
    if why:
        raise UserError([f"--executor ray: a local Ray instance binds its services to every interface, "
                         f"so jppd starts it only in a private network namespace, and {why}; use "
                         f"--executor local, or --ray-address of a cluster you secured yourself"])
    return [*UNSHARE, sys.executable, "-m", "jppd_core.net_isolation", *command]


def main(argv: list[str]) -> int:
    """Inside the new namespace: loopback up, nothing else up, then execute ``argv``."""
    bring_loopback_up()
    if not loopback_only():
        print(f"net_isolation: interfaces other than loopback are up: {sorted(interfaces_up())}",
              file=sys.stderr)
        return 2
    os.environ["JPPD_NET_ISOLATED"] = "1"
    os.execvp(argv[0], argv)
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
