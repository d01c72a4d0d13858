"""Host-side links to robots, chosen by URL: ``udp://HOST:PORT`` or ``serial:///dev/ttyUSB0?baud=115200``.

UDP sends one frame per datagram from a socket connected to the robot (so an ICMP "port
unreachable" shows up as an error instead of silence); serial (pyserial) sends COBS-encoded
frames between 0x00 delimiters. Both give the same small interface: ``send(frame)``,
``receive()`` (the frames that arrived, undecoded), ``fileno()`` for select, ``close()``.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from covcli import CovcliError
from covcli.track.protocol import StreamDeframer, cobs_encode

BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 2000000)


@dataclass(frozen=True)
class LinkAddress:
    scheme: str  # "udp" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 115200

    def __str__(self) -> str:
        if self.scheme == "udp":
            return f"udp://{self.host}:{self.port}"
        return f"serial://{self.device}?baud={self.baud}"


def parse_link_url(text: str) -> LinkAddress:
    """Parse a robot URL; CovcliError with the reason when it is malformed."""
    parts = urlsplit(text)
    if parts.scheme == "udp":
        try:
            port = parts.port
        except ValueError:
            port = None
        if (
            not parts.hostname
            or port is None
            or not 0 < port < 65536
            or parts.path not in ("", "/")
            or parts.query
        ):
            raise CovcliError(
                f"malformed robot URL {text!r}: expected udp://HOST:PORT with a port in 1..65535"
            )
        return LinkAddress("udp", host=parts.hostname, port=port)
    if parts.scheme == "serial":
        device = parts.netloc + parts.path if parts.netloc else parts.path
        if not device or device == "/":
            raise CovcliError(f"malformed robot URL {text!r}: expected serial:///dev/DEVICE[?baud=N]")
        query = parse_qs(parts.query, keep_blank_values=True)
        unknown = set(query) - {"baud"}
        if unknown:
            raise CovcliError(
                f"malformed robot URL {text!r}: unknown option {sorted(unknown)[0]!r} (known: baud)"
            )
        baud = 115200
        if "baud" in query:
            value = query["baud"][-1]
            if not value.isdigit() or int(value) not in BAUD_RATES:
                raise CovcliError(
                    f"malformed robot URL {text!r}: baud must be one of {', '.join(map(str, BAUD_RATES))}"
                )
            baud = int(value)
        return LinkAddress("serial", device=device, baud=baud)
    raise CovcliError(
        f"malformed robot URL {text!r}: expected udp://HOST:PORT or serial:///dev/DEVICE?baud=N"
    )


class UdpTransport:
    def __init__(self, address: LinkAddress):
        self.address = address
        try:
            infos = socket.getaddrinfo(address.host, address.port, socket.AF_INET, socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise CovcliError(
                f"robot at {address}: cannot resolve {address.host!r} ({exc.strerror})"
            ) from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(infos[0][4])
        self.sock.setblocking(False)
        self.refused = False  # an ICMP "port unreachable" came back

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, frame: bytes) -> None:
        try:
            self.sock.send(frame)
        except ConnectionRefusedError:
            self.refused = True
        except OSError:
            pass

    def receive(self) -> list[bytes]:
        frames = []
        while True:
            try:
                frames.append(self.sock.recv(65536))
            except (BlockingIOError, InterruptedError):
                return frames
            except ConnectionRefusedError:
                self.refused = True
            except OSError:
                return frames

    def close(self) -> None:
        self.sock.close()


class SerialTransport:
    def __init__(self, address: LinkAddress):
        import serial  # pyserial

        self.address = address
        try:
            self.port = serial.serial_for_url(
                address.device, baudrate=address.baud, timeout=0, write_timeout=1.0
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise CovcliError(f"robot at {address}: cannot open the serial device ({exc})") from None
        self.deframer = StreamDeframer()
        self.refused = False

    def fileno(self) -> int:
        return self.port.fileno()

    def send(self, frame: bytes) -> None:
        import serial

        try:
            self.port.write(b"\x00" + cobs_encode(frame) + b"\x00")
        except (serial.SerialException, OSError):
            self.refused = True

    def receive(self) -> list[bytes]:
        import serial

        try:
            waiting = self.port.in_waiting
            data = self.port.read(waiting or 1)
        except (serial.SerialException, OSError):
            self.refused = True
            return []
        return self.deframer.feed(data) if data else []

    def close(self) -> None:
        self.port.close()


def open_link(address: LinkAddress):
    return UdpTransport(address) if address.scheme == "udp" else SerialTransport(address)
