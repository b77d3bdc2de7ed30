"""Datagrams the kernel dropped at a UDP socket because it was not read fast enough (Linux).

A sample lost there never reaches the service: no decode error, no gap the service can tell from the
autopilot's own, just a missing ``time_boot_ms``. The kernel counts them per socket, in the last column
(``drops``) of ``/proc/net/udp`` and ``/proc/net/udp6``, on the socket's line (found by its inode). Told apart
from what the link layer refuses, they say the machine (or the service) could not keep up — a starved
core, a flood — rather than that the link lost or corrupted anything.
"""

from __future__ import annotations

import os
import socket

__all__ = ["PROC_TABLES", "drops_at_port", "parse_drops", "udp_drops"]

PROC_TABLES = ("/proc/net/udp", "/proc/net/udp6")


def _rows(table: str) -> list[tuple[int, int, int]]:
    """(local port, inode, drops) of every socket in the text of a /proc/net/udp table."""
    lines = table.splitlines()
    if not lines:
        return []
    header = lines[0].split()
    try:
        # the header has two names over one field twice ("tx_queue rx_queue", "tr tm->when"): inode and drops
        # are counted from the end; local_address is the second field
        from_end_inode = len(header) - header.index("inode")
        from_end_drops = len(header) - header.index("drops")
    except ValueError:
        return []
    rows = []
    for line in lines[1:]:
        fields = line.split()
        if len(fields) < max(from_end_inode, 2):
            continue
        try:
            port = int(fields[1].rsplit(":", 1)[1], 16)
            rows.append((port, int(fields[-from_end_inode]), int(fields[-from_end_drops])))
        except (ValueError, IndexError):
            continue
    return rows


def parse_drops(table: str, inode: int) -> int | None:
    """The ``drops`` of the socket with ``inode`` in the text of a /proc/net/udp table; None if not in it."""
    return next((drops for _, ino, drops in _rows(table) if ino == inode), None)


def _tables() -> list[str]:
    out = []
    for path in PROC_TABLES:
        try:
            with open(path, encoding="ascii") as f:
                out.append(f.read())
        except OSError:
            continue
    return out


def drops_at_port(port: int) -> int | None:
    """Datagrams dropped at every UDP socket bound to local ``port`` (another process's: a benchmark's peer)."""
    found = [drops for table in _tables() for p, _, drops in _rows(table) if p == port]
    return sum(found) if found else None


def udp_drops(sock: socket.socket) -> int | None:
    """Datagrams dropped at ``sock`` so far; None where the kernel does not say (not Linux, no /proc)."""
    try:
        inode = os.fstat(sock.fileno()).st_ino
    except OSError:
        return None
    for table in _tables():
        found = parse_drops(table, inode)
        if found is not None:
            return found
    return None
