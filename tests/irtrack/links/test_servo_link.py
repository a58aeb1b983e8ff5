"""The servo link (docs/servo_link.md): the encoder against a decoder written here from the
spec, the receiving end's sequence rules and watchdog, UDP and serial (pyserial loop://)."""

import re
import time
from pathlib import Path

import numpy as np
import pytest

from irtrack.links.servo_link import (
    LineSplitter,
    SerialServoSender,
    ServoLinkError,
    ServoReceiver,
    UdpServoListener,
    UdpServoSender,
    crc16_ccitt,
    decode_command,
    encode_command,
    open_servo_link,
    parse_link,
)

SPEC = Path(__file__).resolve().parents[3] / "docs" / "servo_link.md"
ANGLES = rb"((?:-?\d+\.\d\d,)*-?\d+\.\d\d)"
LINE = re.compile(rb"^\$(IRSV,1,(\d+),(\d+),(\d+)," + ANGLES + rb")\*([0-9A-F]{4})\r?\n$")


def spec_crc(data: bytes) -> int:
    """The spec's bit-by-bit CRC-16/CCITT-FALSE."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def spec_decode(line: bytes):
    """Version 1 as the spec states it: (seq, t_ms, angles in 0.01 deg as integers)."""
    m = LINE.match(line)
    assert m, line
    body, seq, t_ms, n, angles, crc = m.groups()
    assert int(crc, 16) == spec_crc(body)
    centi = [int(a.replace(b".", b"")) for a in angles.split(b",")]
    assert len(centi) == int(n)
    return int(seq), int(t_ms), centi


def test_crc_check_value_and_the_spec_example():
    assert crc16_ccitt(b"123456789") == spec_crc(b"123456789") == 0x29B1
    example = re.search(rb"\n    (\$IRSV,1,\d[^\n]*)\n", SPEC.read_bytes()).group(1) + b"\n"
    assert spec_decode(example) == (41, 16683, [0, 0, -1250, 325] + [0] * 8)
    angles = [0, 0, -12.5, 3.25] + [0] * 8
    assert encode_command(41, 16683, angles) == example


@pytest.mark.parametrize("seed", range(5))
def test_encoder_agrees_with_the_spec_decoder(seed):
    """Random angles within +-999.99 deg, 1..24 servos, sequence numbers up to 2^32 - 1: the
    spec decoder reads every line, angles to the nearest 0.01 deg; decode_command agrees."""
    rng = np.random.default_rng(seed)
    for _ in range(50):
        n = int(rng.integers(1, 25))
        angles = rng.uniform(-999.99, 999.99, n)
        seq, t_ms = int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32))
        line = encode_command(seq, t_ms, angles)
        s, t, centi = spec_decode(line)
        assert (s, t) == (seq, t_ms)
        assert np.abs(np.array(centi) / 100 - angles).max() <= 0.005 + 1e-9
        cmd = decode_command(line, n)
        assert (cmd.seq, cmd.t_ms) == (seq, t_ms)
        assert np.array_equal(cmd.angles_deg, np.array(centi) / 100)


def test_bad_lines_say_what_is_wrong():
    good = encode_command(1, 2, [1.0, 2.0])
    flipped = good.replace(b"1.00", b"1.01")
    with pytest.raises(ServoLinkError, match="checksum .* does not match"):
        decode_command(flipped)
    body = b"IRSV,2,1,2,1,0.00"
    with pytest.raises(ServoLinkError, match="version"):
        decode_command(b"$" + body + b"*%04X\n" % spec_crc(body))
    with pytest.raises(ServoLinkError, match="this end drives 12"):
        decode_command(good, 12)
    with pytest.raises(ServoLinkError, match=r"expected \$IRSV"):
        decode_command(b"hello\n")
    with pytest.raises(ServoLinkError, match="finite"):
        encode_command(0, 0, [np.nan])


def test_lost_and_reordered_commands_are_counted_and_ignored():
    rx = ServoReceiver(n_servos=2, watchdog_s=1.0)
    line = lambda seq, a: encode_command(seq, 0, [a, -a])  # noqa: E731
    assert rx.feed(line(10, 1.0), 0.00)  # first line: resync
    assert rx.feed(line(11, 2.0), 0.01)
    assert rx.feed(line(14, 3.0), 0.02)  # 12 and 13 lost
    assert not rx.feed(line(13, 9.0), 0.03)  # arrives late: stale, ignored
    assert not rx.feed(line(14, 9.0), 0.04)  # duplicate: stale
    assert not rx.feed(b"$IRSV,1,15*0000\n", 0.05)  # corrupt
    assert rx.command_deg(0.05).tolist() == [3.0, -3.0]
    s = rx.stats
    assert (s.received, s.accepted, s.lost, s.stale, s.corrupt, s.resyncs) == (6, 3, 2, 2, 1, 1)
    wrap = ServoReceiver(n_servos=2)
    assert wrap.feed(line(2**32 - 1, 1.0), 0.0) and wrap.feed(line(0, 2.0), 0.01)
    assert wrap.stats.lost == 0 and wrap.command_deg(0.01).tolist() == [2.0, -2.0]


def test_watchdog_holds_the_last_command_then_goes_to_neutral():
    rx = ServoReceiver(n_servos=2, watchdog_s=0.25, neutral_deg=[1.0, 1.0])
    assert rx.command_deg(0.0).tolist() == [1.0, 1.0]  # nothing yet: neutral
    rx.feed(encode_command(100, 0, [5.0, 6.0]), 1.0)
    assert rx.command_deg(1.2).tolist() == [5.0, 6.0]  # held
    assert rx.command_deg(1.26).tolist() == [1.0, 1.0]  # commands stopped: neutral
    assert rx.command_deg(2.0).tolist() == [1.0, 1.0] and rx.stats.watchdog_trips == 1
    assert rx.feed(encode_command(0, 0, [7.0, 8.0]), 2.1)  # a restarted sender resyncs
    assert rx.command_deg(2.1).tolist() == [7.0, 8.0] and rx.stats.resyncs == 2


def test_udp_link_end_to_end():
    rx = ServoReceiver(n_servos=12)
    listener = UdpServoListener(rx, "127.0.0.1", 0)
    try:
        with open_servo_link(f"udp://127.0.0.1:{listener.port}") as tx:
            assert isinstance(tx, UdpServoSender)
            for k in range(5):
                assert tx.send(np.full(12, float(k)))
            accepted, t0 = 0, time.monotonic()
            while accepted < 5 and time.monotonic() - t0 < 2.0:
                accepted += listener.poll(time.monotonic())
                time.sleep(0.002)
        assert accepted == 5 and tx.stats.sent == 5
        assert rx.command_deg(time.monotonic()).tolist() == [4.0] * 12
        assert (rx.stats.lost, rx.stats.stale) == (0, 0)
    finally:
        listener.close()


@pytest.mark.medium
def test_serial_link_through_a_pyserial_loopback():
    tx = SerialServoSender("loop://", 460800)
    try:
        for k in range(3):
            tx.send([k, 0.5])
        tx.port.timeout = 0.5
        data = tx.port.read(4096)
    finally:
        tx.close()
    split = LineSplitter()
    lines = split.feed(data[:30]) + split.feed(data[30:])
    assert [decode_command(ln).seq for ln in lines] == [0, 1, 2]


@pytest.mark.parametrize("url, kind, opts", [
    ("udp://10.0.0.2:1512", "udp", {"host": "10.0.0.2", "port": 1512}),
    ("serial:///dev/ttyACM0?baud=115200", "serial", {"device": "/dev/ttyACM0", "baud": 115200}),
    ("serial://COM3", "serial", {"device": "COM3", "baud": 460800}),
    ("sim", "sim", {}),
])
def test_link_urls(url, kind, opts):
    assert parse_link(url) == (kind, opts)


@pytest.mark.parametrize("url, match", [
    ("udp://host", "udp://HOST:PORT"), ("tcp://x:1", "expected sim"),
    ("serial:///dev/x?speed=9", "baud=B"), ("serial://?baud=9600", "no device"),
])
def test_bad_link_urls_name_the_forms(url, match):
    with pytest.raises(ServoLinkError, match=match):
        parse_link(url)
