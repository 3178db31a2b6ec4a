"""``flightstack submit | status | abort | pilot | logs``: talk to the standby daemon."""

from __future__ import annotations

import json
import socket
from pathlib import Path
from typing import Any

from flightstack.core.errors import BackendUnreachable, ConfigError
from flightstack.standby import protocol
from flightstack.standby.config import DEFAULT_SOCKET_PATH

REQUEST_TIMEOUT_S = 10.0


def request(obj: dict[str, Any], socket_path: str = DEFAULT_SOCKET_PATH) -> dict[str, Any]:
    """Send one request, return the daemon's answer. BackendUnreachable when no daemon answers."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(REQUEST_TIMEOUT_S)
    try:
        try:
            s.connect(socket_path)
        except OSError as exc:
            raise BackendUnreachable(f"no standby daemon at {socket_path}: {exc.strerror or exc}") from None
        s.sendall(protocol.encode(obj))
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = s.recv(65536)
            if not chunk:
                break
            buf += chunk
    except OSError as exc:
        raise BackendUnreachable(f"standby daemon at {socket_path}: {exc}") from None
    finally:
        s.close()
    try:
        ans = json.loads(buf.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise BackendUnreachable(f"standby daemon at {socket_path} gave no answer") from None
    return ans if isinstance(ans, dict) else {"ok": False, "error": "bad answer"}


def client_main(command: str, *, socket_path: str, mission: str | None = None, as_json: bool = False) -> int:
    """Exit 0 when the daemon accepted, 1 when it refused, 2 on bad input, 3 when unreachable."""
    obj: dict[str, Any] = {"cmd": command}
    if command == "submit":
        assert mission is not None
        p = Path(mission)
        try:
            raw = p.read_bytes()
        except OSError as exc:
            raise ConfigError(f"cannot read: {exc.strerror or exc}", str(p)) from None
        if len(raw) > protocol.MAX_REQUEST_B:
            raise ConfigError("mission above 1 MiB", str(p))
        try:
            obj.update(name=p.name, mission=raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise ConfigError("mission is not UTF-8 text", str(p)) from None
    ans = request(obj, socket_path)
    if as_json or command == "status":
        print(json.dumps(ans, indent=None if not as_json else 1))
    elif ans.get("ok"):
        print(f"{command}: {ans.get('action', 'ok')}")
    if not ans.get("ok"):
        import sys

        sys.stderr.write(f"flightstack {command}: refused: {ans.get('error')}\n")
        return 1
    return 0


def logs_main(log_dir: str, last: int, as_json: bool) -> int:
    from flightstack.log.writer import list_flights

    entries = list_flights(log_dir, last)
    if as_json:
        print(
            json.dumps(
                [
                    {
                        "path": str(e.path),
                        "started_utc": e.started_utc,
                        "mission": e.mission,
                        "size_b": e.size_b,
                        "rows": e.rows,
                        "outcome": e.outcome,
                    }
                    for e in entries
                ]
            )
        )
        return 0
    if not entries:
        print(f"no flights in {log_dir}")
    for e in entries:
        rows = str(e.rows) if e.rows is not None else "?"
        size = f"{e.size_b / 1e6:8.2f} MB"
        print(f"{e.started_utc}  {e.mission:24s} {size}  rows {rows:>7}  {e.outcome or ''}  {e.path}")
    return 0
