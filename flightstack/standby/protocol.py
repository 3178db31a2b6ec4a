"""The daemon's UNIX-socket protocol and its access check.

One request per connection: a JSON object on one line, answered by one JSON object on one line.

    {"cmd": "status"}                                  -> {"ok": true, "state": ..., ...}
    {"cmd": "submit", "name": "x.yaml", "mission": "<YAML text>"}
    {"cmd": "abort"}      land now                      {"cmd": "pilot"}   hand over to the pilot

Errors: ``{"ok": false, "error": "one line"}``. A request is at most ``MAX_REQUEST_B`` bytes.

Access: the socket file is mode 0660, group ``flightstack`` (set by the daemon); on top of the
file mode, each connection's peer credentials (``SO_PEERCRED``: pid, uid, gid) are checked: root,
the daemon's own user, or a user whose groups (read from ``/proc/PID/status``) include the
configured group. Anyone else gets one refusal line and the connection is closed.
"""

from __future__ import annotations

import grp
import json
import os
import socket
import struct
from dataclasses import dataclass
from typing import Any

MAX_REQUEST_B = 1 << 20  # a mission file is at most 1 MiB (the mission loader's own limit too)
COMMANDS = ("status", "submit", "abort", "pilot")
_UCRED = struct.Struct("3i")


@dataclass(frozen=True, slots=True)
class Peer:
    pid: int
    uid: int
    gid: int


def peer_credentials(sock: socket.socket) -> Peer:
    """The connecting process's pid, uid and gid (Linux ``SO_PEERCRED``)."""
    raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _UCRED.size)
    pid, uid, gid = _UCRED.unpack(raw)
    return Peer(pid, uid, gid)


def peer_groups(pid: int) -> set[int]:
    """Supplementary and primary group ids of process ``pid`` (empty if it is gone)."""
    out: set[int] = set()
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Groups:"):
                    out.update(int(g) for g in line.split()[1:])
                elif line.startswith("Gid:"):
                    out.update(int(g) for g in line.split()[1:3])
    except (OSError, ValueError):
        pass
    return out


def group_id(name: str) -> int | None:
    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        return None


def allowed(peer: Peer, *, group_gid: int | None, daemon_uid: int | None = None) -> bool:
    """Root, the daemon's own user, or a member of the configured group."""
    own = os.getuid() if daemon_uid is None else daemon_uid
    if peer.uid == 0 or peer.uid == own:
        return True
    if group_gid is None:
        return False
    return peer.gid == group_gid or group_gid in peer_groups(peer.pid)


def encode(obj: dict[str, Any]) -> bytes:
    return (json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n").encode("utf-8")


def decode_request(line: bytes) -> dict[str, Any]:
    """Parse one request line; ValueError with a one-line reason on anything malformed."""
    try:
        obj = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"request is not one JSON line: {exc}") from None
    if not isinstance(obj, dict) or obj.get("cmd") not in COMMANDS:
        raise ValueError(f"request must be an object with cmd one of {', '.join(COMMANDS)}")
    text_ok = isinstance(obj.get("mission"), str) and isinstance(obj.get("name"), str)
    if obj["cmd"] == "submit" and not text_ok:
        raise ValueError("submit needs name and mission (the YAML text)")
    return obj
