"""The servo link: servo commands from the host to the wing, one text line per command.

The format is specified in docs/servo_link.md (version 1), short enough for a
microcontroller to implement:

    $IRSV,1,<seq>,<t_ms>,<n>,<a_1>,...,<a_n>*<CRC>\\n

seq: uint32 sequence number (+1 per command, wraps); t_ms: the sender's clock [ms, uint32];
n: servo count; a_i: servo i's angle [deg], two decimals; CRC: CRC-16/CCITT-FALSE of the
bytes between '$' and '*', four upper-case hex digits. One line per UDP datagram, or lines
back to back on a serial port.

    encode_command / decode_command     the format itself (ServoLinkError names the fault)
    ServoReceiver                       the receiving end's rules: sequence (lost, stale),
                                        and the watchdog (hold the last command, then
                                        neutral); no transport, time passed in
    ServoSender + open_servo_link       the sending end over udp://HOST:PORT or
                                        serial://DEVICE?baud=B (pyserial)
    UdpServoListener                    datagrams from a UDP port into a ServoReceiver
    LineSplitter                        a byte stream (serial) cut into lines
"""

from __future__ import annotations

import math
import re
import socket
import time
from dataclasses import dataclass, field

import numpy as np

from irtrack.records.errors import IrtrackError

TAG = b"IRSV"
VERSION = 1
MAX_SERVOS = 24
MAX_LINE = 255
MAX_ANGLE_DEG = 999.99
SEQ_MODULUS = 2**32
DEFAULT_BAUD = 460800


class ServoLinkError(IrtrackError):
    """A servo line that is not version-1 format, or a link that cannot be opened."""


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final
    xor (check value of b"123456789": 0x29B1)."""
    crc = 0xFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


@dataclass(frozen=True, eq=False)
class ServoCommand:
    """One command: sequence number, the sender's time [ms] and (n,) servo angles [deg]."""

    seq: int
    t_ms: int
    angles_deg: np.ndarray


def encode_command(seq: int, t_ms: int, angles_deg) -> bytes:
    """One version-1 line, '\\n'-terminated; ServoLinkError for a value the format cannot
    carry (NaN, |angle| > 999.99 deg, more than 24 servos)."""
    a = np.asarray(angles_deg, dtype=np.float64).ravel()
    if not 1 <= len(a) <= MAX_SERVOS:
        raise ServoLinkError(f"{len(a)} servo angles; a line carries 1..{MAX_SERVOS}")
    if not np.all(np.isfinite(a)) or np.abs(a).max() > MAX_ANGLE_DEG:
        raise ServoLinkError(f"servo angles {a.tolist()}: expected finite values within"
                             f" +-{MAX_ANGLE_DEG} deg")
    body = b"%s,%d,%d,%d,%d," % (TAG, VERSION, int(seq) % SEQ_MODULUS,
                                 int(t_ms) % SEQ_MODULUS, len(a))
    body += ",".join(f"{v:.2f}" for v in a).encode("ascii")
    return b"$" + body + b"*%04X\n" % crc16_ccitt(body)


_UINT32 = re.compile(rb"[0-9]+")
_ANGLE = re.compile(rb"-?[0-9]+\.[0-9]{2}")
_CRC = re.compile(rb"[0-9A-F]{4}")


def _uint32(text: bytes, what: str) -> int:
    if not _UINT32.fullmatch(text) or int(text) >= SEQ_MODULUS:
        raise ServoLinkError(f"{what} {text[:20]!r}: expected a decimal uint32")
    return int(text)


def _angle(text: bytes) -> float:
    """One angle field: decimal, optional '-', exactly two decimals, |a| <= 999.99 deg."""
    if not _ANGLE.fullmatch(text) or int(text.replace(b".", b"").lstrip(b"-")) > 99999:
        raise ServoLinkError(f"servo angle {text[:20]!r}: expected a decimal with two"
                             f" decimals within +-{MAX_ANGLE_DEG} deg, e.g. -12.50")
    return float(text)


def decode_command(line: bytes, n_servos: int | None = None) -> ServoCommand:
    """Parse one line, ending in '\\n' or '\\r\\n' (or neither: a UDP datagram's text), by
    the rules of docs/servo_link.md; ServoLinkError says which rule it breaks."""
    line = bytes(line)
    line = line[:-1] if line.endswith(b"\n") else line
    line = line[:-1] if line.endswith(b"\r") else line
    if len(line) > MAX_LINE:
        raise ServoLinkError(f"line of {len(line)} bytes; at most {MAX_LINE}")
    if not line.startswith(b"$") or len(line) < 6 or line[-5:-4] != b"*":
        raise ServoLinkError(f"{line[:40]!r}: expected $IRSV,...*XXXX")
    body, crc_text = line[1:-5], line[-4:]
    if not _CRC.fullmatch(crc_text):
        raise ServoLinkError(f"checksum {crc_text!r}: expected four upper-case hex digits")
    if int(crc_text, 16) != crc16_ccitt(body):
        raise ServoLinkError(f"checksum {crc_text.decode('ascii', 'replace')} does not match"
                             f" the line ({crc16_ccitt(body):04X})")
    fields = body.split(b",")
    if fields[0] != TAG or len(fields) < 5:
        raise ServoLinkError(f"{body[:40]!r}: expected IRSV,version,seq,t_ms,n,angles")
    if fields[1] != b"%d" % VERSION:
        raise ServoLinkError(f"servo line version {fields[1][:20]!r}; this end speaks {VERSION}")
    seq, t_ms = _uint32(fields[2], "sequence number"), _uint32(fields[3], "time")
    n = _uint32(fields[4], "servo count")
    if len(fields) - 5 != n or not 1 <= n <= MAX_SERVOS:
        raise ServoLinkError(f"servo count {n} with {len(fields) - 5} angles")
    if n_servos is not None and n != n_servos:
        raise ServoLinkError(f"{n} servo angles; this end drives {n_servos}")
    return ServoCommand(seq, t_ms, np.array([_angle(f) for f in fields[5:]]))


# -- the receiving end ------------------------------------------------------------------------
@dataclass
class ReceiverStats:
    """received: lines seen, each either accepted (applied) or rejected (stale or corrupt);
    lost: sequence numbers skipped; stale: duplicates or older than the last accepted
    (reordered), ignored; corrupt: lines that break the format (rule 1), ignored; resyncs:
    accepted whatever their number (first, or after the watchdog); watchdog_trips: times the
    servos went to neutral."""

    received: int = 0
    accepted: int = 0
    lost: int = 0
    stale: int = 0
    corrupt: int = 0
    resyncs: int = 0
    watchdog_trips: int = 0

    @property
    def rejected(self) -> int:
        """Lines ignored: stale + corrupt (received = accepted + rejected)."""
        return self.stale + self.corrupt


@dataclass
class ServoReceiver:
    """The receiving end's rules (docs/servo_link.md), independent of the transport.

    Args:
        n_servos: servos driven; lines with another count are corrupt.
        watchdog_s: no accepted command for this long -> neutral (the last one is held
            until then).
        neutral_deg: (n_servos,) angles of the safe state (default zeros).
    """

    n_servos: int = 12
    watchdog_s: float = 0.25
    neutral_deg: np.ndarray | None = None
    stats: ReceiverStats = field(default_factory=ReceiverStats)

    def __post_init__(self):
        if not self.watchdog_s > 0:
            raise ServoLinkError(f"watchdog_s must be > 0, found {self.watchdog_s}")
        neutral = np.zeros(self.n_servos) if self.neutral_deg is None else self.neutral_deg
        self.neutral_deg = np.asarray(neutral, dtype=np.float64).reshape(self.n_servos)
        self.last: ServoCommand | None = None
        self.last_accepted_s = -math.inf
        self.tripped = True  # nothing accepted yet: neutral, next line resyncs

    def feed(self, line: bytes, now_s: float) -> bool:
        """One received line at time now_s [s]; True when accepted as the new command."""
        self.stats.received += 1
        self.check(now_s)
        try:
            cmd = decode_command(line, self.n_servos)
        except ServoLinkError:
            self.stats.corrupt += 1
            return False
        if self.tripped or self.last is None:
            self.stats.resyncs += 1
        else:
            ahead = (cmd.seq - self.last.seq) % SEQ_MODULUS
            if not 0 < ahead < SEQ_MODULUS // 2:
                self.stats.stale += 1
                return False
            self.stats.lost += ahead - 1
        self.last, self.last_accepted_s, self.tripped = cmd, now_s, False
        self.stats.accepted += 1
        return True

    def check(self, now_s: float) -> bool:
        """Run the watchdog at now_s; True while the servos are at neutral."""
        if not self.tripped and now_s - self.last_accepted_s > self.watchdog_s:
            self.tripped = True
            self.stats.watchdog_trips += 1
        return self.tripped

    def command_deg(self, now_s: float) -> np.ndarray:
        """(n_servos,) angles to apply at now_s: the last accepted command, or neutral when
        none has been accepted for watchdog_s."""
        if self.check(now_s) or self.last is None:
            return self.neutral_deg.copy()
        return self.last.angles_deg.copy()


class LineSplitter:
    """Bytes of a stream (a serial port) -> complete lines; a line longer than MAX_LINE is
    dropped up to its end (the receiver counts what it then sees as corrupt)."""

    def __init__(self):
        self._buf = b""

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        *lines, self._buf = self._buf.split(b"\n")
        if len(self._buf) > MAX_LINE:
            self._buf = b""
        return [ln + b"\n" for ln in lines if ln]


class UdpServoListener:
    """A UDP port whose datagrams (one line each) feed a ServoReceiver."""

    def __init__(self, receiver: ServoReceiver, address: str = "127.0.0.1", port: int = 1512):
        self.receiver = receiver
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((address, int(port)))
        except OSError as exc:
            self.sock.close()
            raise ServoLinkError(f"cannot open the servo port {address}:{port}"
                                 f" ({exc.strerror or exc}); pass another --servo-port") from None
        self.port = self.sock.getsockname()[1]

    def poll(self, now_s: float) -> int:
        """Feed every datagram waiting; returns how many were accepted."""
        self.sock.setblocking(False)
        accepted = 0
        while True:
            try:
                data = self.sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                return accepted
            except OSError:
                return accepted
            accepted += self.receiver.feed(data, now_s)

    def serve(self, deliver, stop, clock=time.monotonic) -> None:
        """Until `stop` (a threading.Event) is set, hand each datagram to
        deliver(line, arrival time [s of clock]): the loop of a receiving thread."""
        self.sock.settimeout(0.05)
        while not stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:  # closed
                return
            deliver(data, clock())

    def close(self) -> None:
        self.sock.close()


# -- the sending end --------------------------------------------------------------------------
@dataclass
class SenderStats:
    sent: int = 0
    send_errors: int = 0
    bytes_sent: int = 0


class ServoSender:
    """Numbers and encodes commands and writes them to a transport (`_write(bytes)`)."""

    kind = "none"

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self._t0 = clock()
        self.seq = 0
        self.stats = SenderStats()

    def send(self, angles_deg) -> bool:
        """Send one command; False (counted) when the transport refused it."""
        line = encode_command(self.seq, round(1e3 * (self.clock() - self._t0)), angles_deg)
        self.seq = (self.seq + 1) % SEQ_MODULUS
        try:
            self._write(line)
        except (OSError, TimeoutError) as exc:
            self.stats.send_errors += 1
            self.last_error = str(exc)
            return False
        self.stats.sent += 1
        self.stats.bytes_sent += len(line)
        return True

    def _write(self, line: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class UdpServoSender(ServoSender):
    kind = "udp"

    def __init__(self, host: str, port: int, clock=time.monotonic):
        super().__init__(clock)
        self.target = (host, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def _write(self, line: bytes) -> None:
        self.sock.sendto(line, self.target)

    def close(self) -> None:
        self.sock.close()


class SerialServoSender(ServoSender):
    kind = "serial"

    def __init__(self, device: str, baud: int = DEFAULT_BAUD, clock=time.monotonic):
        import serial  # pyserial, only for serial links

        super().__init__(clock)
        try:
            # a full output buffer blocks a write for at most 20 ms, then counts as an error
            self.port = serial.serial_for_url(device, baudrate=int(baud), write_timeout=0.02)
        except (serial.SerialException, ValueError) as exc:
            raise ServoLinkError(f"cannot open serial port {device!r} at {baud} baud ({exc});"
                                 " check the device name (ls /dev/tty*) and its"
                                 " permissions") from None

    def _write(self, line: bytes) -> None:
        import serial

        try:
            self.port.write(line)
        except serial.SerialTimeoutException as exc:  # the port's buffer is full
            raise TimeoutError(str(exc)) from None
        except serial.SerialException as exc:
            raise OSError(str(exc)) from None

    def close(self) -> None:
        self.port.close()


def parse_link(url: str) -> tuple[str, dict]:
    """'udp://HOST:PORT' -> ('udp', {host, port}); 'serial://DEVICE?baud=B' -> ('serial',
    {device, baud}); 'sim' -> ('sim', {}). ServoLinkError names the expected forms."""
    forms = "expected sim, udp://HOST:PORT or serial://DEVICE?baud=B"
    if url == "sim":
        return "sim", {}
    if url.startswith("udp://"):
        host, sep, port = url[len("udp://"):].rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ServoLinkError(f"servo link {url!r}: {forms} (e.g. udp://127.0.0.1:1512)")
        return "udp", {"host": host, "port": int(port)}
    if url.startswith("serial://"):
        device, _, query = url[len("serial://"):].partition("?")
        baud = DEFAULT_BAUD
        for item in filter(None, query.split("&")):
            key, _, value = item.partition("=")
            if key != "baud" or not value.isdigit() or int(value) <= 0:
                raise ServoLinkError(f"servo link {url!r}: unknown or bad option {item!r};"
                                     " the one option is baud=B, e.g. ?baud=460800")
            baud = int(value)
        if not device:
            raise ServoLinkError(f"servo link {url!r}: no device; {forms}"
                                 " (e.g. serial:///dev/ttyACM0?baud=460800)")
        return "serial", {"device": device, "baud": baud}
    raise ServoLinkError(f"servo link {url!r}: {forms}")


def open_servo_link(url: str, clock=time.monotonic) -> ServoSender:
    """A sender for 'udp://HOST:PORT' or 'serial://DEVICE?baud=B' ('sim' is the closed
    loop's in-process plant: irtrack.closedloop builds it)."""
    kind, opts = parse_link(url)
    if kind == "udp":
        return UdpServoSender(opts["host"], opts["port"], clock)
    if kind == "serial":
        return SerialServoSender(opts["device"], opts["baud"], clock)
    raise ServoLinkError(f"servo link {url!r} is built by the closed loop, not opened here")
