"""A NatNet server: answers clients on the command port and streams frames of data.

    with NatNetServer(model, "127.0.0.1", 1510, 1511) as server:
        for frame in source:            # StreamFrames, paced by the source
            server.send(frame)

Command port (a background thread): connect -> server info (the client is registered),
model-definition request -> model definitions, frame request -> the newest frame,
keep-alive -> the client stays registered, disconnect -> it is dropped, anything else ->
"unrecognized request". A client silent for `client_timeout_s` is dropped.

Data: unicast (default) sends each frame to every registered client, at the address its
connect came from (the client's command socket, where NatNet clients read unicast data);
multicast (`multicast_group`, e.g. 239.255.42.99) sends it once to group:data_port.

Stamps are time.monotonic_ns() ticks (clock frequency 1e9 in the server info).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass

from irtrack.links.natnet import packets
from irtrack.links.natnet.model import StreamFrame, StreamModel
from irtrack.records.errors import IrtrackError

log = logging.getLogger(__name__)

CLOCK_HZ = 1_000_000_000
DEFAULT_MULTICAST_GROUP = "239.255.42.99"


def clock_ticks() -> int:
    """The server's high-resolution clock [ns ticks]."""
    return time.monotonic_ns()


class NatNetServerError(IrtrackError):
    """The server cannot start (a port in use, a bad address)."""


@dataclass
class ServerStats:
    """Counters of a running server."""

    frames_sent: int = 0
    datagrams_sent: int = 0
    send_errors: int = 0
    connects: int = 0
    requests: int = 0
    bad_requests: int = 0


def _bind(address: str, port: int, what: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        sock.bind((address, port))
    except OSError as exc:
        sock.close()
        hint = ("is Motive or another irtrack-serve running? pass another port"
                if getattr(exc, "errno", None) in (98, 10048) else "check the address and port")
        raise NatNetServerError(f"cannot open the NatNet {what} port {address}:{port}"
                                f" ({exc.strerror or exc}); {hint}") from None
    return sock


class NatNetServer:
    """NatNet 3.1 server of one StreamModel.

    Args:
        model: what the model definitions describe.
        address: local address to bind (127.0.0.1 = this machine only).
        command_port / data_port: NatNet's ports (Motive: 1510 / 1511).
        multicast_group: stream data to this group instead of unicast to each client.
        client_timeout_s: a unicast client silent this long is dropped.
    """

    def __init__(self, model: StreamModel, address: str = "127.0.0.1", command_port: int = 1510,
                 data_port: int = 1511, multicast_group: str | None = None,
                 client_timeout_s: float = 30.0):
        for name, port in (("command", command_port), ("data", data_port)):
            if not 0 <= int(port) <= 65535:
                raise NatNetServerError(f"{name} port {port}: expected 0..65535")
        self.model = model
        self.multicast_group = multicast_group
        self.client_timeout_s = float(client_timeout_s)
        self.stats = ServerStats()
        self._clients: dict[tuple[str, int], float] = {}  # address -> last heard [monotonic s]
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._last: StreamFrame | None = None
        self._command = _bind(address, int(command_port), "command")
        try:
            self._data = _bind(address, int(data_port), "data")
        except NatNetServerError:
            self._command.close()
            raise
        self.address = address
        self.command_port = self._command.getsockname()[1]
        self.data_port = self._data.getsockname()[1]
        if multicast_group is not None:
            self._setup_multicast(address)
        self._command.settimeout(0.1)
        self._thread = threading.Thread(target=self._serve_commands, name="natnet-commands",
                                        daemon=True)
        self._thread.start()

    def _setup_multicast(self, address: str) -> None:
        try:
            socket.inet_aton(self.multicast_group)
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            if address not in ("", "0.0.0.0"):
                self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                      socket.inet_aton(address))
        except OSError as exc:
            self.close()
            raise NatNetServerError(f"multicast group {self.multicast_group!r} on {address}:"
                                    f" {exc}; pass a group such as"
                                    f" {DEFAULT_MULTICAST_GROUP}") from None

    # -- lifetime
    def close(self) -> None:
        """Stop the command thread and close both sockets (idempotent)."""
        self._stop.set()
        thread = getattr(self, "_thread", None)
        if thread is not None and thread.is_alive() and thread is not threading.current_thread():
            thread.join(timeout=1.0)
        for sock in (getattr(self, "_command", None), getattr(self, "_data", None)):
            if sock is not None:
                sock.close()

    def __enter__(self) -> NatNetServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def clients(self) -> list[tuple[str, int]]:
        """Registered unicast clients (address, port)."""
        with self._lock:
            return list(self._clients)

    # -- data
    def send(self, frame: StreamFrame) -> int:
        """Stream one frame; returns the datagrams sent (clients reached, or 1 multicast)."""
        self._last = frame
        data = packets.frame_of_data(frame, self.model, clock_ticks())
        if self.multicast_group is not None:
            targets = [(self.multicast_group, self.data_port)]
        else:
            self._expire_clients()
            targets = self.clients
        sent = 0
        for target in targets:
            try:
                self._data.sendto(data, target)
                sent += 1
            except OSError as exc:
                self.stats.send_errors += 1
                log.debug("frame to %s:%d not sent: %s", *target, exc)
        self.stats.frames_sent += 1
        self.stats.datagrams_sent += sent
        return sent

    def _expire_clients(self) -> None:
        now = time.monotonic()
        with self._lock:
            gone = [a for a, t in self._clients.items() if now - t > self.client_timeout_s]
            for a in gone:
                del self._clients[a]
        for a in gone:
            log.info("NatNet client %s:%d silent for %.0f s: dropped", *a, self.client_timeout_s)

    # -- commands
    def _serve_commands(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self._command.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            try:
                self._handle(data, addr)
            except packets.NatNetPacketError as exc:
                self.stats.bad_requests += 1
                log.debug("bad request from %s:%d: %s", *addr, exc)

    def _reply(self, data: bytes, addr) -> None:
        try:
            self._command.sendto(data, addr)
        except OSError as exc:
            self.stats.send_errors += 1
            log.debug("reply to %s:%d not sent: %s", *addr, exc)

    def _handle(self, data: bytes, addr) -> None:
        message_id, payload = packets.parse_request(data)
        self.stats.requests += 1
        if message_id == packets.NAT_CONNECT:
            self._reply(packets.server_info(CLOCK_HZ, self.data_port, self.multicast_group), addr)
            with self._lock:
                new = addr not in self._clients
                self._clients[addr] = time.monotonic()
            self.stats.connects += 1
            if new:
                log.info("NatNet client %s:%d connected", *addr)
        elif message_id == packets.NAT_KEEPALIVE:
            with self._lock:
                if addr in self._clients:
                    self._clients[addr] = time.monotonic()
        elif message_id == packets.NAT_REQUEST_MODELDEF:
            self._reply(packets.model_definitions(self.model), addr)
        elif message_id == packets.NAT_REQUEST_FRAMEOFDATA:
            last = self._last
            if last is not None:
                self._reply(packets.frame_of_data(last, self.model, clock_ticks()), addr)
        elif message_id == packets.NAT_DISCONNECT:
            with self._lock:
                gone = self._clients.pop(addr, None) is not None
            if gone:
                log.info("NatNet client %s:%d disconnected", *addr)
        else:
            if message_id == packets.NAT_REQUEST:
                log.debug("request %r from %s:%d not supported", packets.request_text(payload),
                          *addr)
            self._reply(packets.unrecognized_request(), addr)
