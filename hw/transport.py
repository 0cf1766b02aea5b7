r"""Byte links between the phone and the IOIO board: TCP and serial, pure Python.

The IOIO-OTG talks to an Android phone over ADB (the IOIO app forwards a TCP socket on
the phone, port 4545, to the board), over Android's OpenAccessory, or as a USB CDC
serial device to a computer. Each is a byte stream; :class:`TcpLink` and
:class:`SerialLink` wrap the first and the last with one interface:

* ``send(data)`` writes all of ``data``;
* ``receive(timeout_s=0.0)`` returns the bytes that have arrived (``b""`` if none came
  within the timeout);
* ``close()``; both count ``bytes_sent`` and ``bytes_received``.

A closed or broken link raises :class:`LinkLost` from ``send`` and ``receive``: the
caller (:class:`hw.phone.PhoneLoop`) turns the motors off and soft-closes; it never
retries a command into a dead link. Only the standard library is used (``socket``,
``select``, ``termios``), so this runs under Termux or Chaquopy.
"""

from __future__ import annotations

import os
import select
import socket

__all__ = ["LinkLost", "TcpLink", "SerialLink", "IOIO_ADB_PORT"]

#: the TCP port the IOIO's ADB connection is forwarded to on the phone
IOIO_ADB_PORT = 4545
_CHUNK = 65536


class LinkLost(ConnectionError):
    """The link to the board is closed or broken."""


class _Link:
    def __init__(self) -> None:
        self.bytes_sent = 0
        self.bytes_received = 0
        self.closed = False

    def _check_open(self) -> None:
        if self.closed:
            raise LinkLost("the link is closed")

    def _send_all(self, write, waitable, data: bytes, what: str) -> None:
        """Write all of ``data`` with ``write`` (which may take part of it), waiting on
        ``waitable`` while it would block."""
        self._check_open()
        view = memoryview(data)
        while view:
            try:
                n = write(view)
            except BlockingIOError:
                select.select([], [waitable], [], 1.0)
                continue
            except OSError as exc:
                self.close()
                raise LinkLost(f"{what} failed: {exc}") from None
            view = view[n:]
            self.bytes_sent += n


class TcpLink(_Link):
    """A TCP byte stream; ``TcpLink.connect(host, port)`` or around an accepted socket."""

    def __init__(self, sock: socket.socket) -> None:
        super().__init__()
        self.sock = sock
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)

    @classmethod
    def connect(cls, host: str, port: int = IOIO_ADB_PORT, timeout_s: float = 5.0) -> TcpLink:
        try:
            sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as exc:
            raise LinkLost(f"cannot connect to {host}:{port}: {exc}") from None
        return cls(sock)

    def send(self, data: bytes) -> None:
        self._send_all(self.sock.send, self.sock, data, "send")

    def receive(self, timeout_s: float = 0.0) -> bytes:
        self._check_open()
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        if not ready:
            return b""
        out = bytearray()
        while True:
            try:
                chunk = self.sock.recv(_CHUNK)
            except BlockingIOError:
                break
            except OSError as exc:
                self.close()
                raise LinkLost(f"receive failed: {exc}") from None
            if not chunk:
                if out:  # deliver what came before the end; the next call reports it
                    break
                self.close()
                raise LinkLost("the other end closed the link")
            out += chunk
            if len(chunk) < _CHUNK:
                break
        self.bytes_received += len(out)
        return bytes(out)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.sock.close()
            except OSError:
                pass


class SerialLink(_Link):
    """A serial device (the IOIO as USB CDC, ``/dev/ttyACM0``) or any file descriptor of
    a terminal, in raw mode (no echo, no line discipline, 8N1)."""

    def __init__(self, path_or_fd: str | int, baud: int = 115200) -> None:
        super().__init__()
        import termios

        self.fd = path_or_fd if isinstance(path_or_fd, int) else os.open(path_or_fd, os.O_RDWR | os.O_NOCTTY)
        os.set_blocking(self.fd, False)
        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise ValueError(f"unsupported baud rate {baud}")
        attrs = termios.tcgetattr(self.fd)
        attrs[0] = 0  # iflag: no translation, no flow control
        attrs[1] = 0  # oflag: raw output
        attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL
        attrs[3] = 0  # lflag: no echo, no canonical mode, no signals
        attrs[4] = attrs[5] = speed
        termios.tcsetattr(self.fd, termios.TCSANOW, attrs)

    def send(self, data: bytes) -> None:
        self._send_all(lambda view: os.write(self.fd, view), self.fd, data, "serial write")

    def receive(self, timeout_s: float = 0.0) -> bytes:
        self._check_open()
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return b""
        try:
            out = os.read(self.fd, _CHUNK)
        except BlockingIOError:
            return b""
        except OSError as exc:
            self.close()
            raise LinkLost(f"serial read failed: {exc}") from None
        if not out:
            self.close()
            raise LinkLost("the serial device closed")
        self.bytes_received += len(out)
        return out

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                os.close(self.fd)
            except OSError:
                pass
