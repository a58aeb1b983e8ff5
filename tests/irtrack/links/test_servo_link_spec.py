"""docs/servo_link.md rule by rule: for each field of the line format and each receiving-end
rule, one line the spec accepts and one it forbids, decoded by decode_command and fed to a
ServoReceiver (whose counts must say which); then a hypothesis property test of the decoder
against an acceptor written here from the spec's table alone."""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irtrack.links.servo_link import ServoLinkError, ServoReceiver, decode_command, encode_command


def crc(body: bytes) -> int:
    """The spec's bit-by-bit CRC-16/CCITT-FALSE."""
    value = 0xFFFF
    for b in body:
        value ^= b << 8
        for _ in range(8):
            value = ((value << 1) ^ 0x1021) if value & 0x8000 else value << 1
            value &= 0xFFFF
    return value


def line(body: bytes, end: bytes = b"\n") -> bytes:
    """$BODY*CRC with the right CRC of BODY."""
    return b"$" + body + b"*%04X" % crc(body) + end


def fields(version=b"1", seq=b"7", t_ms=b"100", n=b"2", angles=(b"1.00", b"-2.50")) -> bytes:
    return b",".join([b"IRSV", version, seq, t_ms, n, *angles])


# a sequence number whose line's CRC has a letter (so that its lower case differs)
LETTERED = next(b"%d" % i for i in range(100) if not (b"%04X" % crc(fields(seq=b"%d" % i))
                                                       ).isdigit())
# (rule of the spec, a line it accepts, a line it forbids)
RULES = [
    ("$IRSV start and tag", line(fields()), line(fields()).replace(b"$IRSV", b"$IRSX", 1)),
    ("version 1", line(fields()), line(fields(version=b"2"))),
    ("seq decimal uint32", line(fields(seq=b"4294967295")), line(fields(seq=b"4294967296"))),
    ("seq decimal, no sign", line(fields(seq=b"0")), line(fields(seq=b"+5"))),
    ("seq decimal, no exponent", line(fields(seq=b"1000")), line(fields(seq=b"1e3"))),
    ("t_ms decimal uint32", line(fields(t_ms=b"4294967295")), line(fields(t_ms=b"-1"))),
    ("t_ms decimal, no blanks", line(fields(t_ms=b"5")), line(fields(t_ms=b" 5"))),
    ("n is the number of angles", line(fields(n=b"2")), line(fields(n=b"3"))),
    ("n at most 24", line(fields(n=b"24", angles=[b"0.00"] * 24)),
     line(fields(n=b"25", angles=[b"0.00"] * 25))),
    ("n at least 1", line(fields(n=b"1", angles=[b"0.00"])), line(fields(n=b"0", angles=[]))),
    ("angle: exactly two decimals", line(fields(angles=[b"5.00", b"0.00"])),
     line(fields(angles=[b"5.0", b"0.00"]))),
    ("angle: not three decimals", line(fields(angles=[b"5.25", b"0.00"])),
     line(fields(angles=[b"12345.678", b"0.00"]))),
    ("angle: a decimal point", line(fields(angles=[b"5.00", b"0.00"])),
     line(fields(angles=[b"5", b"0.00"]))),
    ("angle: optional '-' only", line(fields(angles=[b"-5.00", b"0.00"])),
     line(fields(angles=[b"+5.00", b"0.00"]))),
    ("angle: |a| <= 999.99", line(fields(angles=[b"-999.99", b"999.99"])),
     line(fields(angles=[b"1000.00", b"0.00"]))),
    ("angle: decimal, no exponent", line(fields(angles=[b"10.00", b"0.00"])),
     line(fields(angles=[b"1e308", b"0.00"]))),
    ("angle: decimal digits only", line(fields(angles=[b"10.00", b"0.00"])),
     line(fields(angles=[b"1_0.00", b"0.00"]))),
    ("angle: no blanks", line(fields(angles=[b"5.00", b"0.00"])),
     line(fields(angles=[b" 5.00 ", b"0.00"]))),
    ("angle: not inf or nan", line(fields(angles=[b"0.00", b"0.00"])),
     line(fields(angles=[b"inf", b"nan"]))),
    ("crc: upper-case hex", line(fields(seq=LETTERED)),
     b"$" + fields(seq=LETTERED) + b"*%04x\n" % crc(fields(seq=LETTERED))),
    ("crc: of the bytes between $ and *", line(fields()),
     b"$" + fields() + b"*%04X\n" % (crc(fields()) ^ 0x0100)),
    ("end: \\r\\n allowed", line(fields(), b"\r\n"), line(fields(), b"\r\r\n")),
    ("at most 255 bytes", line(fields(n=b"24", angles=[b"-999.99"] * 24)),
     line(fields(n=b"24", angles=[b"-0000999.99"] * 24))),
]


@pytest.mark.parametrize("rule, good, bad", RULES, ids=[r[0] for r in RULES])
def test_each_format_rule_accepts_its_example_and_rejects_its_breach(rule, good, bad):
    """Rule 1: a line that breaks the format is ignored and counted as corrupt; the one that
    keeps it is applied. The receiver's counts tell the two apart (received = accepted +
    rejected)."""
    n = int(good.split(b",")[4])
    cmd = decode_command(good, n)
    assert cmd.angles_deg.shape == (n,)
    with pytest.raises(ServoLinkError):
        decode_command(bad, None)
    rx = ServoReceiver(n_servos=n)
    assert rx.feed(good, 0.0)
    assert not rx.feed(bad, 0.01)
    s = rx.stats
    assert (s.received, s.accepted, s.corrupt, s.stale, s.rejected) == (2, 1, 1, 0, 1)


def test_the_issue_s_angles_are_corrupt_not_applied():
    """The angles issue 27 found applied (1e308, 1_0.00, " 5.00 ", +5, 5, 12345.678) with a
    valid CRC: each is corrupt now, and the command held is the last valid one."""
    rx = ServoReceiver(n_servos=2)
    assert rx.feed(line(fields(seq=b"1", angles=[b"3.00", b"4.00"])), 0.0)
    for i, a in enumerate([b"1e308", b"1_0.00", b" 5.00 ", b"+5", b"5", b"12345.678"]):
        assert not rx.feed(line(fields(seq=b"%d" % (i + 2), angles=[a, b"0.00"])), 0.01)
    assert (rx.stats.accepted, rx.stats.corrupt) == (1, 6)
    assert rx.command_deg(0.02).tolist() == [3.0, 4.0]


def test_rule_2_sequence_ahead_is_accepted_behind_is_stale():
    rx = ServoReceiver(n_servos=1, watchdog_s=1.0)
    one = lambda seq: encode_command(seq, 0, [1.0])  # noqa: E731
    assert rx.feed(one(2**32 - 2), 0.0)
    assert rx.feed(one(1), 0.01)  # d = 3 (wrapped): accepted, 2 lost
    assert not rx.feed(one(0), 0.02)  # d = 2^32 - 1 >= 2^31: stale
    assert not rx.feed(one(1), 0.03)  # d = 0: duplicate, stale
    assert not rx.feed(one(1 + 2**31), 0.04)  # d = 2^31: not < 2^31, stale
    assert rx.feed(one(2**31), 0.05)  # d = 2^31 - 1: accepted
    s = rx.stats
    assert (s.accepted, s.lost, s.stale, s.rejected) == (3, 2 + 2**31 - 2, 3, 3)


def test_rule_3_the_first_line_and_the_first_after_the_watchdog_resync():
    rx = ServoReceiver(n_servos=1, watchdog_s=0.25)
    assert rx.feed(encode_command(1000, 0, [1.0]), 0.0)  # first: any number
    assert not rx.feed(encode_command(5, 0, [2.0]), 0.1)  # behind, watchdog not tripped: stale
    assert rx.command_deg(0.5).tolist() == [0.0]  # tripped
    assert rx.feed(encode_command(5, 0, [2.0]), 0.6)  # accepted whatever its number
    assert (rx.stats.resyncs, rx.stats.stale, rx.stats.watchdog_trips) == (2, 1, 1)


def test_rule_4_hold_then_neutral_until_the_next_valid_line():
    rx = ServoReceiver(n_servos=1, watchdog_s=0.25)
    rx.feed(encode_command(1, 0, [9.0]), 0.0)
    assert rx.command_deg(0.25).tolist() == [9.0]  # held up to the watchdog time
    assert rx.command_deg(0.26).tolist() == [0.0]  # then neutral
    assert not rx.feed(line(fields(n=b"1", seq=b"2", angles=[b"1e308"])), 0.3)
    assert rx.command_deg(0.3).tolist() == [0.0]  # a corrupt line does not leave neutral
    assert rx.feed(encode_command(2, 0, [4.0]), 0.4)
    assert rx.command_deg(0.4).tolist() == [4.0]


def test_rule_5_angles_beyond_the_limits_are_clipped_by_the_plant():
    """A valid 999.99 deg command moves the simulated servo to its limit, never beyond."""
    from synthetic_data.plant import N_STATIONS, MorphingPlant

    plant = MorphingPlant()
    limit = plant.params.servo_limit_deg
    command = decode_command(line(fields(n=b"12", angles=[b"999.99", b"-999.99"] * 6)), 12)
    plant.advance(command.angles_deg, int(round(2.0 / plant.h)))
    assert N_STATIONS == 12
    assert np.abs(plant.angle_deg).max() <= limit + 1e-9
    assert np.abs(plant.angle_deg).min() == pytest.approx(limit, abs=1e-3)


# -- the decoder against the spec's table ------------------------------------------------------
SPEC_LINE = re.compile(
    rb"\$(IRSV,1,([0-9]+),([0-9]+),([0-9]+),((?:-?[0-9]+\.[0-9]{2},)*-?[0-9]+\.[0-9]{2}))"
    rb"\*([0-9A-F]{4})\r?\n?")


def spec_accepts(raw: bytes):
    """The spec's table, written independently of irtrack: None when the line breaks it, else
    (seq, t_ms, angles in 0.01 deg)."""
    m = SPEC_LINE.fullmatch(raw)
    if not m or len(raw.rstrip(b"\n").rstrip(b"\r")) > 255:
        return None
    body, seq, t_ms, n, angles, crc_text = m.groups()
    centi = [int(a.replace(b".", b"")) for a in angles.split(b",")]
    if (int(crc_text, 16) != crc(body) or int(seq) >= 2**32 or int(t_ms) >= 2**32
            or int(n) != len(centi) or not 1 <= int(n) <= 24
            or any(abs(c) > 99999 for c in centi)):
        return None
    return int(seq), int(t_ms), centi


ANGLE_TEXT = st.one_of(
    st.from_regex(rb"\A-?[0-9]{1,4}\.[0-9]{2}\Z"),  # mostly valid, some > 999.99
    st.sampled_from([b"1e308", b"1_0.00", b" 5.00 ", b"+5", b"5", b"12345.678", b"5.0", b"inf",
                     b"nan", b"-", b".50", b"5.", b"0x10", b"\xff.00", b"--1.00", b"1.00\n"]),
    st.binary(max_size=6),
)
UINT_TEXT = st.one_of(st.integers(0, 2**32 + 10).map(lambda v: b"%d" % v),
                      st.sampled_from([b"", b"+1", b"-1", b"1e3", b" 1", b"01", b"4294967296"]))


@st.composite
def candidate_lines(draw):
    """Lines near the format: fields drawn valid or not, a right or wrong CRC, an end."""
    angles = draw(st.lists(ANGLE_TEXT, min_size=0, max_size=26))
    n = draw(st.one_of(st.just(b"%d" % len(angles)), UINT_TEXT))
    version = draw(st.sampled_from([b"1", b"1", b"1", b"2", b"01", b""]))
    body = b",".join([b"IRSV", version, draw(UINT_TEXT), draw(UINT_TEXT), n, *angles])
    code = crc(body) ^ draw(st.sampled_from([0, 0, 0, 1, 0x8000]))
    crc_text = draw(st.sampled_from([b"%04X" % code, b"%04X" % code, b"%04x" % code]))
    end = draw(st.sampled_from([b"\n", b"\r\n", b"", b"\r\r\n", b"\n\n"]))
    return b"$" + body + b"*" + crc_text + end


@settings(max_examples=400, deadline=None)
@given(candidate_lines())
@pytest.mark.medium
def test_decoder_accepts_exactly_the_lines_the_spec_accepts(raw):
    """For any line near the format, decode_command accepts it if and only if the spec does,
    and then reads the same sequence number, time and angles (0.01 deg exactly)."""
    want = spec_accepts(raw)
    try:
        cmd = decode_command(raw)
    except ServoLinkError:
        assert want is None, raw
        return
    assert want is not None, raw
    assert (cmd.seq, cmd.t_ms) == want[:2]
    assert np.array_equal(np.round(cmd.angles_deg * 100).astype(int), want[2])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-99999, 99999), min_size=1, max_size=24),
       st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1))
@pytest.mark.medium
def test_every_line_the_encoder_writes_is_one_the_spec_accepts(centi, seq, t_ms):
    raw = encode_command(seq, t_ms, np.array(centi) / 100)
    assert spec_accepts(raw) == (seq, t_ms, centi)
