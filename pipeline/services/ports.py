"""Whose port is it: a server the project starts on a fixed port checks first that nothing
else listens there, and afterwards that the listener is its own process (a health check
answered by another server on the same port is not proof). A clash is one line naming the
port and who holds it, not a failure minutes later against the wrong server."""

from __future__ import annotations

import os
import socket
from pathlib import Path

LISTEN = "0A"  # TCP state LISTEN in /proc/net/tcp


class PortInUse(RuntimeError):
    """A fixed port the project needs is held by another process."""


def is_free(port: int, host: str = "127.0.0.1", kind: int = socket.SOCK_STREAM) -> bool:
    """Whether `port` can be bound on `host` now (TCP; `kind=socket.SOCK_DGRAM`: UDP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody holds now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def listeners(port: int, proto: str = "tcp") -> set[int]:
    """The pids with a listening TCP socket (or a bound UDP one) on `port` (any address),
    from /proc (Linux; elsewhere, or without the right to look, an empty set)."""
    inodes = set()
    for table in (f"/proc/net/{proto}", f"/proc/net/{proto}6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            bound = f[3] == LISTEN if proto == "tcp" else True
            if len(f) > 9 and bound and int(f[1].rsplit(":", 1)[1], 16) == port:
                inodes.add(f[9])
    if not inodes:
        return set()
    pids = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for fd in (proc / "fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:[") and link[8:-1] in inodes:
                    pids.add(int(proc.name))
                    break
        except OSError:
            continue
    return pids


def describe(pid: int) -> str:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
    except OSError:
        cmd = "?"
    return f"pid {pid} ({' '.join(cmd.split())[:80]})"


def holder(port: int, proto: str = "tcp") -> str:
    pids = sorted(listeners(port, proto))
    return ", ".join(describe(p) for p in pids) if pids else "another process"


def require_free(port: int, what: str, setting: str, host: str = "127.0.0.1") -> None:
    """PortInUse, one line, when `port` is taken: what needs it, who holds it, how to move."""
    if not is_free(port, host):
        raise PortInUse(
            f"port {port} ({what}) is in use by {holder(port)}: stop it, or set {setting} "
            "to a free port"
        )


def require_free_udp(port: int, what: str, setting: str, host: str = "127.0.0.1") -> None:
    """The same for a UDP port (BACnet/IP)."""
    if not is_free(port, host, socket.SOCK_DGRAM):
        raise PortInUse(
            f"UDP port {port} on {host} ({what}) is in use by {holder(port, 'udp')}: stop it, "
            f"or set {setting} to a free port"
        )


def owned_by(port: int, group: int) -> bool:
    """Whether the listener on `port` belongs to process group `group` (a server started with
    start_new_session=True leads its own group, workers included)."""
    pids = listeners(port)
    if not pids:
        return True  # cannot see (not Linux, or no right to look): trust the health check
    for pid in pids:
        try:
            if os.getpgid(pid) == group:
                return True
        except ProcessLookupError:
            continue
    return False


def main(argv: list[str] | None = None) -> int:
    """`python -m pipeline.services.ports PORT:WHAT ...` (make ui): one line, exit 2, when
    one of the ports is taken."""
    import sys

    for arg in argv if argv is not None else sys.argv[1:]:
        port, _, what = arg.partition(":")
        try:
            require_free(int(port), what or "a server", "the port in the Makefile")
        except PortInUse as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
