"""The foot-IMU protocol: framing, CRC, the text variant and resynchronization."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from capture.imu.protocol import (
    SYNC,
    DeviceInfo,
    ImuSample,
    LogLine,
    Message,
    ProtocolError,
    StreamDecoder,
    command_bytes,
    crc16_ccitt,
    encode_info,
    encode_sample,
    format_text_info,
    format_text_sample,
    parse_text_line,
)

INFO = DeviceInfo(chip="mpu6050", rate_hz=200, accel_range_g=16, gyro_range_dps=2000, name="L")


def sample(seq: int, quat: bool = False) -> ImuSample:
    q = (0.9238795, 0.0, 0.3826834, 0.0) if quat else None
    return ImuSample(seq, 1_000_000 + 5000 * seq, (0.01 * seq, -0.5, 1.0), (10.0, -200.5, 3.25), q)


def samples_of(messages: Sequence[object]) -> list[ImuSample]:
    return [m for m in messages if isinstance(m, ImuSample)]


def test_crc_check_value() -> None:
    # The catalogue check value of CRC-16/CCITT-FALSE.
    assert crc16_ccitt(b"123456789") == 0x29B1


def test_binary_round_trip_within_one_count() -> None:
    frames = encode_info(INFO) + b"".join(encode_sample(sample(i), INFO) for i in range(5))
    dec = StreamDecoder()
    out = dec.feed(frames)
    assert out[0] == INFO
    got = samples_of(out)
    assert [s.seq for s in got] == list(range(5))
    for s in got:
        ref = sample(s.seq)
        assert s.device_time_us == ref.device_time_us
        assert np.allclose(s.accel_g, ref.accel_g, atol=16 / 32768)
        assert np.allclose(s.gyro_dps, ref.gyro_dps, atol=2000 / 32768)
    assert dec.stats.frames == 6 and dec.stats.crc_errors == 0 and dec.pending_bytes == 0


def test_orientation_frame_and_saturation() -> None:
    loud = ImuSample(7, 42, (20.0, -20.0, 0.0), (2500.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    got = samples_of(StreamDecoder(INFO).feed(encode_sample(loud, INFO)))[0]
    assert got.quat is not None and np.allclose(got.quat, (1.0, 0.0, 0.0, 0.0), atol=1e-4)
    # The chip saturates at its full scale; so does the frame.
    assert got.accel_g[0] == pytest.approx(16 * 32767 / 32768)
    assert got.accel_g[1] == pytest.approx(-16.0)
    assert got.gyro_dps[0] == pytest.approx(2000 * 32767 / 32768)


def test_any_chunking_gives_the_same_messages() -> None:
    stream = b"".join(encode_sample(sample(i, quat=i % 2 == 0), INFO) for i in range(20))
    whole = samples_of(StreamDecoder().feed(stream))
    dec = StreamDecoder()
    pieces: list[Message] = []
    rng = np.random.default_rng(1)
    i = 0
    while i < len(stream):
        n = int(rng.integers(1, 9))
        pieces += dec.feed(stream[i : i + n])
        i += n
    assert samples_of(pieces) == whole and len(whole) == 20


def test_garbage_and_corrupted_bytes_resynchronize() -> None:
    frames = [encode_sample(sample(i), INFO) for i in range(10)]
    bad = bytearray(frames[3])
    bad[9] ^= 0x40  # a flipped bit in the payload: the CRC must catch it
    noise = bytes([0x00, 0xFF, 0xA5, 0x13, 0xA5]) + SYNC[:1]
    stream = noise + b"".join(frames[:3]) + bytes(bad) + b"\x07\xa5" + b"".join(frames[4:])
    dec = StreamDecoder()
    got = samples_of(dec.feed(stream))
    assert [s.seq for s in got] == [0, 1, 2, 4, 5, 6, 7, 8, 9]
    assert dec.stats.crc_errors >= 1
    assert dec.stats.discarded_bytes >= len(noise)


def test_partial_frame_waits_then_completes_or_is_dropped() -> None:
    frame = encode_sample(sample(1), INFO)
    dec = StreamDecoder()
    assert samples_of(dec.feed(encode_sample(sample(0), INFO) + frame[:11])) == [
        samples_of(StreamDecoder().feed(encode_sample(sample(0), INFO)))[0]
    ]
    assert dec.pending_bytes == 11
    assert [s.seq for s in samples_of(dec.feed(frame[11:]))] == [1]
    # A port closed mid-frame: the stub is dropped and counted, the next frame decodes.
    dec.feed(frame[:7])
    dec.reset()
    assert dec.pending_bytes == 0 and dec.stats.discarded_bytes >= 7
    assert [s.seq for s in samples_of(dec.feed(encode_sample(sample(2), INFO)))] == [2]


def test_info_sets_the_scale_of_later_samples() -> None:
    small = DeviceInfo(accel_range_g=2, gyro_range_dps=250)
    s = ImuSample(0, 0, (1.0, 0.0, -1.5), (100.0, 0.0, 0.0))
    dec = StreamDecoder()
    got = samples_of(dec.feed(encode_info(small) + encode_sample(s, small)))[0]
    assert got.accel_g[2] == pytest.approx(-1.5, abs=1e-4)
    assert got.gyro_dps[0] == pytest.approx(100.0, abs=0.01)
    assert dec.info.accel_range_g == 2


def test_text_variant_round_trip_and_checksum() -> None:
    line = format_text_sample(sample(3, quat=True))
    got = parse_text_line(line)
    assert isinstance(got, ImuSample) and got.seq == 3 and got.quat is not None
    assert np.allclose(got.gyro_dps, sample(3).gyro_dps, atol=1e-3)
    assert parse_text_line(format_text_info(INFO)) == INFO
    plain = format_text_sample(sample(4), checksum=False)
    assert isinstance(parse_text_line(plain), ImuSample)
    broken = line.replace("S,3,", "S,4,")
    with pytest.raises(ValueError, match="checksum"):
        parse_text_line(broken)
    with pytest.raises(ValueError, match="fields"):
        parse_text_line("S,1,2,3\n")
    assert isinstance(parse_text_line("# MPU-6050 ready\n"), LogLine)


def test_mixed_text_and_binary_stream() -> None:
    stream = (
        b"booting...\r\n"
        + format_text_info(INFO).encode()
        + format_text_sample(sample(0)).encode()
        + b"S,1,oops*00\n"
        + encode_sample(sample(1), INFO)
        + b"half a li"  # cut off by the next binary frame
        + encode_sample(sample(2), INFO)
    )
    dec = StreamDecoder()
    out = dec.feed(stream)
    assert [s.seq for s in samples_of(out)] == [0, 1, 2]
    assert any(isinstance(m, LogLine) and m.text == "booting..." for m in out)
    assert dec.stats.bad_lines == 1 and dec.stats.lines == 2


def test_commands_and_encoding_errors() -> None:
    assert command_bytes("rate 100") == b"RATE 100\n"
    assert command_bytes("MODE BIN") == b"MODE BIN\n"
    with pytest.raises(ProtocolError, match="unknown command"):
        command_bytes("REBOOT")
    with pytest.raises(ProtocolError, match="seq"):
        encode_sample(ImuSample(70000, 0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))
