"""A serial line for the AscTec emulator: a pty master (or a real port) paced to the 8N1 line rate.

A pty ignores the baud rate, so bytes leave and are taken in no faster than ``baud / 10`` bytes/s,
in bursts of at most one 16-byte FIFO after the line was idle: the emulated link's bandwidth
limits are real (docs/asctec.md).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import time
import tty
from typing import Any

from flightstack.core.errors import ConfigError

FIFO_BURST_B = 16  # an idle UART banks at most one FIFO's worth of line time


class PacedPort:
    """A pty master or a real serial port, with both directions paced to 8N1 at ``baud``."""

    def __init__(self, port: str | None, baud: int) -> None:
        self.baud = baud
        self._bps = baud / 10.0
        self._serial: Any = None
        self._slave_fd: int | None = None
        if port is None:
            master, slave = os.openpty()
            tty.setraw(slave)  # no echo, no line discipline: a byte pipe like a UART
            os.set_blocking(master, False)
            self.fd = master
            self._slave_fd = slave  # kept open so the pty lives until we close the master
            self.path = os.ttyname(slave)
        else:
            import serial

            try:
                self._serial = serial.Serial(port, baudrate=baud, timeout=0, write_timeout=0)
            except (serial.SerialException, OSError) as exc:
                raise ConfigError(f"cannot open serial port {port!r}: {exc}", "--asctec") from exc
            self.fd = self._serial.fileno()
            os.set_blocking(self.fd, False)
            self.path = port
        self.tx = bytearray()
        self._rx_wire = bytearray()
        self._tx_tokens = 0.0
        self._rx_tokens = 0.0
        self._t_last = time.monotonic()
        self.rx_bytes = 0
        self.tx_bytes = 0
        self.max_tx_backlog_b = 0
        self.closed = False
        self.hangup = False

    def pump(self, wait_s: float) -> bytes:
        """Wait up to ``wait_s`` for I/O, move paced bytes both ways, return bytes 'received'."""
        if self.closed:
            time.sleep(wait_s)
            return b""
        now = time.monotonic()
        dt = now - self._t_last
        self._t_last = now
        # A UART shifts bytes out back to back while its queue is non-empty, so credit for line
        # time accrues without limit while bytes wait (a late loop iteration loses no bandwidth);
        # an idle line banks at most one FIFO's worth.
        self._tx_tokens = min(self._tx_tokens + dt * self._bps, len(self.tx) + FIFO_BURST_B)
        self._rx_tokens = min(self._rx_tokens + dt * self._bps, len(self._rx_wire) + FIFO_BURST_B)
        wfds = [self.fd] if self.tx and self._tx_tokens >= 1.0 else []
        try:
            r, w, _ = select.select([self.fd], wfds, [], wait_s)
        except (OSError, ValueError):
            self.hangup = True
            return b""
        if r:
            try:
                data = os.read(self.fd, 4096)
                if data:
                    self._rx_wire += data
            except BlockingIOError:
                pass
            except OSError as exc:
                # EIO on a pty master: the backend side has not opened it yet or closed it; both normal
                if exc.errno != errno.EIO:
                    self.hangup = True
        if self.tx and self._tx_tokens >= 1.0:
            n = min(len(self.tx), int(self._tx_tokens))
            try:
                k = os.write(self.fd, self.tx[:n])
                del self.tx[:k]
                self._tx_tokens -= k
                self.tx_bytes += k
            except BlockingIOError:
                pass
            except OSError as exc:
                if exc.errno != errno.EIO:
                    self.hangup = True
        out = b""
        if self._rx_wire and self._rx_tokens >= 1.0:
            n = min(len(self._rx_wire), int(self._rx_tokens))
            out = bytes(self._rx_wire[:n])
            del self._rx_wire[:n]
            self._rx_tokens -= n
            self.rx_bytes += n
        return out

    def send(self, data: bytes) -> None:
        self.tx += data
        if len(self.tx) > self.max_tx_backlog_b:
            self.max_tx_backlog_b = len(self.tx)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._serial is not None:
            with contextlib.suppress(OSError):
                self._serial.close()
        else:
            with contextlib.suppress(OSError):
                os.close(self.fd)
            if self._slave_fd is not None:
                with contextlib.suppress(OSError):
                    os.close(self._slave_fd)
