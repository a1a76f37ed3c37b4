"""The foot-IMU serial protocol: binary frames with a CRC, and a line-based text variant.

The full specification (with a firmware sketch) is in ``docs/imu.md``. In short, every
binary frame is::

    A5 5A | type (1) | length (1) | payload (length bytes) | CRC-16 (2, little-endian)

with the CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, no reflection, no
final XOR) over ``type``, ``length`` and the payload. Multi-byte fields are little-endian.

- ``0x01`` sample: ``seq u16, device_time_us u32, ax ay az i16, gx gy gz i16`` (18 bytes);
- ``0x02`` sample with orientation: the same plus ``qw qx qy qz i16`` (Q14, 26 bytes);
- ``0x10`` device info: ``version u8, chip u8, rate_hz u16, accel_range_g u8,
  gyro_range_dps u16``, then the device's name in ASCII (up to 24 bytes).

Accelerometer and gyroscope counts are signed 16-bit at the device's full scale: 32768
counts are ``accel_range_g`` g and ``gyro_range_dps`` degrees per second (an MPU-6050 at
+-16 g and +-2000 dps sends its registers as they are: 2048 LSB/g, 16.4 LSB/dps).

The text variant sends one record a line (``\\n``-terminated, ``\\r`` ignored), values in g
and degrees per second, with an optional NMEA-style checksum ``*hh`` (XOR of the characters
before the ``*``, two hex digits)::

    S,<seq>,<device_time_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>[,<qw>,<qx>,<qy>,<qz>][*hh]
    I,<version>,<chip>,<rate_hz>,<accel_range_g>,<gyro_range_dps>,<name>[*hh]
    # any log line (ignored)

The host configures the device with text commands, one a line: ``MODE BIN``, ``MODE TEXT``,
``RATE <hz>``, ``INFO``, ``START``, ``STOP``.

:class:`StreamDecoder` takes bytes as they come (any chunking, both variants mixed) and
returns messages; it resynchronizes after garbage, a corrupted frame or a partial frame.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from capture.errors import CaptureError

SYNC = b"\xa5\x5a"
TYPE_SAMPLE = 0x01
TYPE_SAMPLE_QUAT = 0x02
TYPE_INFO = 0x10
PROTOCOL_VERSION = 1
HEADER_BYTES = 4  # sync (2), type, length
CRC_BYTES = 2
MAX_PAYLOAD = 64
MAX_NAME_BYTES = 24
# A text line longer than this is garbage (a sample line is under 100 characters).
MAX_LINE = 160
FULL_SCALE_COUNTS = 32768.0
QUAT_ONE = 16384.0  # Q14
SEQ_MODULO = 1 << 16
DEVICE_TIME_MODULO_US = 1 << 32  # micros() wraps after 71.6 minutes

_SAMPLE = struct.Struct("<HI6h")
_QUAT = struct.Struct("<4h")
_INFO = struct.Struct("<BBHBH")

CHIP_IDS = {"unknown": 0x00, "mpu6050": 0x68, "bno055": 0xA0}
CHIP_NAMES = {v: k for k, v in CHIP_IDS.items()}
# Full-scale settings a device starts with until it reports its own (an MPU-6050 set to
# AFS_SEL=3 and FS_SEL=3: a kicking foot reaches 10-15 g and 1500 dps).
DEFAULT_ACCEL_RANGE_G = 16
DEFAULT_GYRO_RANGE_DPS = 2000
COMMANDS = ("MODE BIN", "MODE TEXT", "INFO", "START", "STOP")


class ProtocolError(CaptureError, ValueError):
    """A message that cannot be encoded (a field out of range)."""


@dataclass(frozen=True)
class DeviceInfo:
    """What the device says about itself."""

    version: int = PROTOCOL_VERSION
    chip: str = "mpu6050"
    rate_hz: int = 200
    accel_range_g: int = DEFAULT_ACCEL_RANGE_G
    gyro_range_dps: int = DEFAULT_GYRO_RANGE_DPS
    name: str = ""


@dataclass(frozen=True)
class ImuSample:
    """One reading in device units: g, degrees per second, a unit quaternion (w, x, y, z)."""

    seq: int
    device_time_us: int
    accel_g: tuple[float, float, float]
    gyro_dps: tuple[float, float, float]
    quat: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class LogLine:
    """A text line from the device that is no record (a boot banner, a '#' comment)."""

    text: str


Message = ImuSample | DeviceInfo | LogLine


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF); ``crc16_ccitt(b"123456789") == 0x29B1``."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def _frame(msg_type: int, payload: bytes) -> bytes:
    body = bytes((msg_type, len(payload))) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt(body))


def _counts(values: tuple[float, float, float], full_scale: float, what: str) -> list[int]:
    out = []
    for v in values:
        c = round(v / full_scale * FULL_SCALE_COUNTS)
        out.append(max(-32768, min(32767, c)))  # the chip saturates at full scale
    if len(out) != 3:
        raise ProtocolError(f"{what} needs 3 values, got {len(out)}")
    return out


def encode_sample(sample: ImuSample, info: DeviceInfo | None = None) -> bytes:
    """A binary sample frame (values saturate at the device's full scale)."""
    info = info or DeviceInfo()
    if not 0 <= sample.seq < SEQ_MODULO:
        raise ProtocolError(f"seq must be 0..65535, got {sample.seq}")
    if not 0 <= sample.device_time_us < DEVICE_TIME_MODULO_US:
        raise ProtocolError(f"device_time_us must fit 32 bits, got {sample.device_time_us}")
    accel = _counts(sample.accel_g, info.accel_range_g, "accel")
    gyro = _counts(sample.gyro_dps, info.gyro_range_dps, "gyro")
    payload = _SAMPLE.pack(sample.seq, sample.device_time_us, *accel, *gyro)
    if sample.quat is None:
        return _frame(TYPE_SAMPLE, payload)
    q = [max(-32768, min(32767, round(v * QUAT_ONE))) for v in sample.quat]
    return _frame(TYPE_SAMPLE_QUAT, payload + _QUAT.pack(*q))


def encode_info(info: DeviceInfo) -> bytes:
    name = info.name.encode("ascii", errors="replace")[:MAX_NAME_BYTES]
    chip = CHIP_IDS.get(info.chip, 0)
    head = _INFO.pack(info.version, chip, info.rate_hz, info.accel_range_g, info.gyro_range_dps)
    return _frame(TYPE_INFO, head + name)


def _with_checksum(body: str) -> str:
    x = 0
    for ch in body:
        x ^= ord(ch)
    return f"{body}*{x:02X}\n"


def format_text_sample(sample: ImuSample, checksum: bool = True) -> str:
    fields = [str(sample.seq), str(sample.device_time_us)]
    fields += [f"{v:.5f}" for v in sample.accel_g] + [f"{v:.3f}" for v in sample.gyro_dps]
    if sample.quat is not None:
        fields += [f"{v:.5f}" for v in sample.quat]
    body = "S," + ",".join(fields)
    return _with_checksum(body) if checksum else body + "\n"


def format_text_info(info: DeviceInfo, checksum: bool = True) -> str:
    body = (
        f"I,{info.version},{info.chip},{info.rate_hz},{info.accel_range_g},"
        f"{info.gyro_range_dps},{info.name}"
    )
    return _with_checksum(body) if checksum else body + "\n"


def command_bytes(command: str) -> bytes:
    """A host-to-device command line (``RATE <hz>`` or one of :data:`COMMANDS`)."""
    text = command.strip().upper()
    if text not in COMMANDS:
        parts = text.split()
        if not (len(parts) == 2 and parts[0] == "RATE" and parts[1].isdigit()):
            raise ProtocolError(
                f"unknown command {command!r}; expected RATE <hz> or one of {', '.join(COMMANDS)}"
            )
    return (text + "\n").encode("ascii")


class _BadLine(ValueError):
    pass


def parse_text_line(line: str) -> Message:
    """One text record; :class:`ValueError` naming the problem if it is malformed."""
    text = line.rstrip("\r\n")
    if text.startswith("#") or not text:
        return LogLine(text)
    if "*" in text:
        body, _, given = text.rpartition("*")
        x = 0
        for ch in body:
            x ^= ord(ch)
        if given.upper() != f"{x:02X}":
            raise _BadLine(f"checksum {given!r} does not match {x:02X}")
        text = body
    fields = text.split(",")
    try:
        if fields[0] == "S" and len(fields) in (9, 13):
            seq, t_us = int(fields[1]), int(fields[2])
            if not (0 <= seq < SEQ_MODULO and 0 <= t_us < DEVICE_TIME_MODULO_US):
                raise _BadLine("seq or device time out of range")
            v = [float(x) for x in fields[3:]]
            q = (v[6], v[7], v[8], v[9]) if len(v) == 10 else None
            return ImuSample(seq, t_us, (v[0], v[1], v[2]), (v[3], v[4], v[5]), q)
        if fields[0] == "I" and len(fields) >= 6:
            return DeviceInfo(
                int(fields[1]),
                fields[2],
                int(fields[3]),
                int(fields[4]),
                int(fields[5]),
                ",".join(fields[6:]),
            )
    except ValueError as exc:
        raise _BadLine(f"bad number: {exc}") from exc
    if fields[0] in ("S", "I"):
        raise _BadLine(f"record {fields[0]!r} with {len(fields)} fields")
    return LogLine(line.rstrip("\r\n"))


@dataclass
class DecoderStats:
    frames: int = 0  # binary frames with a good CRC
    lines: int = 0  # text records parsed
    crc_errors: int = 0
    bad_lines: int = 0
    discarded_bytes: int = 0  # garbage skipped while resynchronizing
    info: DeviceInfo | None = field(default=None)


def _printable(byte: int) -> bool:
    return 0x20 <= byte < 0x7F


class StreamDecoder:
    """Bytes in (any chunking), messages out; both protocol variants, resynchronizing."""

    def __init__(self, info: DeviceInfo | None = None) -> None:
        self._buf = bytearray()
        self.info = info or DeviceInfo()
        self.stats = DecoderStats()

    @property
    def pending_bytes(self) -> int:
        """Bytes held back: the start of a frame or line that has not fully arrived."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial frame (the port was closed); it counts as discarded."""
        self.stats.discarded_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[Message]:
        self._buf.extend(data)
        out: list[Message] = []
        while self._buf:
            head = self._buf[0]
            if head == SYNC[0]:
                step = self._binary(out)
            elif _printable(head):
                step = self._text(out)
            else:
                step = self._skip_garbage()
            if step == 0:
                break  # waiting for more bytes
        return out

    def _discard(self, n: int) -> int:
        del self._buf[:n]
        self.stats.discarded_bytes += n
        return n

    def _skip_garbage(self) -> int:
        # Up to the next byte that can start a frame or a line.
        for i in range(1, len(self._buf)):
            b = self._buf[i]
            if b == SYNC[0] or _printable(b):
                return self._discard(i)
        return self._discard(len(self._buf))

    def _binary(self, out: list[Message]) -> int:
        buf = self._buf
        if len(buf) < 2:
            return 0
        if buf[1] != SYNC[1]:
            return self._discard(1)
        if len(buf) < HEADER_BYTES:
            return 0
        msg_type, length = buf[2], buf[3]
        if msg_type not in (TYPE_SAMPLE, TYPE_SAMPLE_QUAT, TYPE_INFO) or length > MAX_PAYLOAD:
            return self._discard(1)
        total = HEADER_BYTES + length + CRC_BYTES
        if len(buf) < total:
            return 0
        body = bytes(buf[2 : HEADER_BYTES + length])
        (crc,) = struct.unpack_from("<H", buf, HEADER_BYTES + length)
        if crc != crc16_ccitt(body):
            self.stats.crc_errors += 1
            return self._discard(1)  # the sync may be a payload byte: search again after it
        message = self._parse_binary(msg_type, body[2:])
        if message is None:
            self.stats.crc_errors += 1
            return self._discard(1)
        del buf[:total]
        self.stats.frames += 1
        out.append(message)
        return total

    def _parse_binary(self, msg_type: int, payload: bytes) -> Message | None:
        if msg_type in (TYPE_SAMPLE, TYPE_SAMPLE_QUAT):
            want = _SAMPLE.size + (_QUAT.size if msg_type == TYPE_SAMPLE_QUAT else 0)
            if len(payload) != want:
                return None
            seq, t_us, *counts = _SAMPLE.unpack_from(payload)
            a_scale = self.info.accel_range_g / FULL_SCALE_COUNTS
            g_scale = self.info.gyro_range_dps / FULL_SCALE_COUNTS
            accel = (counts[0] * a_scale, counts[1] * a_scale, counts[2] * a_scale)
            gyro = (counts[3] * g_scale, counts[4] * g_scale, counts[5] * g_scale)
            quat = None
            if msg_type == TYPE_SAMPLE_QUAT:
                q = _QUAT.unpack_from(payload, _SAMPLE.size)
                quat = (q[0] / QUAT_ONE, q[1] / QUAT_ONE, q[2] / QUAT_ONE, q[3] / QUAT_ONE)
            return ImuSample(seq, t_us, accel, gyro, quat)
        if len(payload) < _INFO.size:
            return None
        version, chip, rate, a_range, g_range = _INFO.unpack_from(payload)
        if a_range == 0 or g_range == 0:
            return None
        name = payload[_INFO.size :].decode("ascii", errors="replace")
        info = DeviceInfo(version, CHIP_NAMES.get(chip, "unknown"), rate, a_range, g_range, name)
        self._set_info(info)
        return info

    def _set_info(self, info: DeviceInfo) -> None:
        self.info = info
        self.stats.info = info

    def _text(self, out: list[Message]) -> int:
        buf = self._buf
        end = buf.find(b"\n", 0, MAX_LINE)
        sync = buf.find(SYNC, 0, end if end >= 0 else MAX_LINE)
        if sync > 0:
            return self._discard(sync)  # text cut short by a binary frame: garbage
        if end < 0:
            if len(buf) >= MAX_LINE:
                return self._discard(1)
            return 0
        raw = bytes(buf[: end + 1])
        del buf[: end + 1]
        try:
            message = parse_text_line(raw.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            self.stats.bad_lines += 1
            self.stats.discarded_bytes += len(raw)
            return len(raw)
        if isinstance(message, DeviceInfo):
            if message.accel_range_g <= 0 or message.gyro_range_dps <= 0:
                self.stats.bad_lines += 1
                return len(raw)
            self._set_info(message)
        if not isinstance(message, LogLine):
            self.stats.lines += 1
        out.append(message)
        return len(raw)
