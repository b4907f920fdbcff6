"""RS485 laser distance sensors: a Modbus RTU client (pymodbus) and a plain serial ASCII line reader.

Both implement ``RangeSensor`` and never make up a distance: a timeout, a CRC error, a reply of
the wrong function code or length, a Modbus exception, an error line, an out-of-range or stale
value gives a reading without a distance and with its reason. A port that vanishes (a cable
pulled, a USB adapter reset) is reported the same way, and reopened on the next read.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

from fruitservo.backends.protocols import RangeReading, validated_range

MODBUS_READ_HOLDING, MODBUS_READ_INPUT = 3, 4


@dataclass(frozen=True, slots=True, kw_only=True)
class ModbusLaserParams:
    """Where the distance lives on the sensor and how to scale it."""

    port: str
    baudrate: int = 9600
    unit_id: int = 1
    register: int = 0            # first register holding the distance
    registers: int = 1           # 1 (16 bit) or 2 (32 bit, high word first)
    input_registers: bool = False  # function 4 instead of 3
    scale_m: float = 0.001       # metres per count
    signed: bool = False
    min_m: float = 0.005
    max_m: float = 1.0
    timeout_s: float = 0.05
    max_age_s: float = 0.1       # a reply slower than this is stale by the time it arrives
    parity: str = "N"
    stopbits: int = 1


def check_register_reply(frame: bytes, unit_id: int, function: int, registers: int) -> str:
    """Why a raw Modbus RTU reply to a register read is not the one asked for ('' when it is).

    pymodbus checks the CRC and the unit id; it decodes a reply of another function code (a
    function-6 echo, a function-4 reply to a function-3 request) or with a byte count that does not
    match the request as if it were registers. The reply must be: unit, function, byte count
    2 x registers, that many data bytes, two CRC bytes.
    """
    expected_len = 3 + 2 * registers + 2
    if len(frame) < 3:
        return f"reply of {len(frame)} bytes is too short"
    if frame[1] != function:
        return f"reply has function code {frame[1]}, the request was function {function}"
    if frame[2] != 2 * registers or len(frame) != expected_len:
        return (f"reply byte count {frame[2]} and length {len(frame)} do not match {registers} register(s) "
                f"({2 * registers} data bytes, {expected_len} in all)")
    if frame[0] != unit_id:
        return f"reply from unit {frame[0]}, asked unit {unit_id}"
    return ""


class ModbusLaser:
    """Polls a distance register over Modbus RTU."""

    def __init__(self, params: ModbusLaserParams) -> None:
        from pymodbus import FramerType
        from pymodbus.client import ModbusSerialClient

        if params.registers not in (1, 2):
            raise ValueError(f"registers = {params.registers}: a distance fills 1 or 2 registers")
        self.params = params
        self._reply = bytearray()  # raw bytes received for the request in flight
        self._client = ModbusSerialClient(
            params.port, framer=FramerType.RTU, baudrate=params.baudrate, parity=params.parity,
            stopbits=params.stopbits, timeout=params.timeout_s, retries=0, trace_packet=self._trace,
        )
        self._client.connect()

    def _trace(self, sending: bool, data: bytes) -> bytes:
        if not sending:
            self._reply += data
        return data

    def read(self) -> RangeReading:
        """One polled distance (or why there is none)."""
        from pymodbus.exceptions import ModbusException

        p = self.params
        stamp = time.monotonic()
        function = MODBUS_READ_INPUT if p.input_registers else MODBUS_READ_HOLDING
        read = self._client.read_input_registers if p.input_registers else self._client.read_holding_registers
        self._reply.clear()
        try:
            if not self._client.connected:
                self._client.connect()
            response = read(p.register, count=p.registers, device_id=p.unit_id)
        except ModbusException as exc:  # timeouts and bad frames (CRC) end up here
            return RangeReading(None, stamp, f"no valid reply: {exc}", answered=False)
        except OSError as exc:  # the port vanished; the next read reconnects
            self._client.close()
            return RangeReading(None, stamp, f"port lost: {exc}", answered=False)
        if response.isError():
            return RangeReading(None, stamp, f"Modbus exception reply: {response}", answered=False)
        wrong = check_register_reply(bytes(self._reply), p.unit_id, function, p.registers)
        if wrong:
            return RangeReading(None, stamp, wrong, answered=False)
        if time.monotonic() - stamp > p.max_age_s:
            return RangeReading(None, stamp, f"stale: the reply took {time.monotonic() - stamp:.3f} s", answered=False)
        words = list(response.registers)
        raw = words[0] if p.registers == 1 else (words[0] << 16) | words[1]
        bits = 16 * p.registers
        if p.signed and raw >= 1 << (bits - 1):
            raw -= 1 << bits
        return validated_range(raw * p.scale_m, stamp, p.min_m, p.max_m)

    def close(self) -> None:
        """Release the serial port."""
        self._client.close()


# A distance line such as "D=0312.5mm", "312.5" or "dist: 312.5 mm"; anything else is not a distance.
DEFAULT_LINE_PATTERN = r"\s*(?:[A-Za-z]+\s*[=:]\s*)?(?P<value>[-+]?\d+(?:\.\d+)?)\s*(?:mm|m)?\s*"
TERMINATORS = {"any": rb"\r\n|\r|\n", "lf": rb"\n", "cr": rb"\r", "crlf": rb"\r\n"}


@dataclass(frozen=True, slots=True, kw_only=True)
class AsciiLaserParams:
    """A sensor that streams text lines. ``line_pattern`` must match a whole line and name the number
    ``value``; a line that does not match (``E255``, ``Err 15: out of range``) reports no distance."""

    port: str
    baudrate: int = 115200
    scale_m: float = 0.001       # metres per unit of the number in the line
    min_m: float = 0.005
    max_m: float = 1.0
    max_age_s: float = 0.1       # a line older than this is stale
    line_pattern: str = DEFAULT_LINE_PATTERN
    terminator: str = "any"      # any (CR, LF or CR LF), lf, cr or crlf
    max_line_bytes: int = 128    # a longer run without a terminator is dropped as garbage


@dataclass(frozen=True, slots=True)
class ParsedLine:
    """What one line says: a distance in the sensor's unit, or why not."""

    value: float | None
    reason: str = ""


def parse_distance_line(line: bytes, pattern: re.Pattern[str]) -> ParsedLine:
    """A line of the sensor's grammar: the number it carries, or the reason it carries none."""
    text = line.decode("ascii", errors="replace")
    match = pattern.fullmatch(text)
    if match is None:
        return ParsedLine(None, f"not a distance line: {line[:40]!r}")
    return ParsedLine(float(match.group("value")))


class AsciiLaser:
    """Reads the newest complete line from a streaming serial sensor.

    Each ``read`` drains what has arrived. A line is stamped with the earliest time it can have
    arrived, the previous drain (the OS may have held it since then), so a line that sat in the
    buffer never passes as fresh: call ``read`` at least every ``max_age_s``. The newest complete
    line decides: an error or garbage line after a distance means no distance now. A line from
    before the port was lost is never served once it is open again.
    """

    def __init__(self, params: AsciiLaserParams) -> None:
        import serial

        if params.terminator not in TERMINATORS:
            raise ValueError(f"terminator = {params.terminator!r}: one of {', '.join(TERMINATORS)}")
        pattern = re.compile(params.line_pattern)
        if "value" not in pattern.groupindex:
            raise ValueError(f"line_pattern {params.line_pattern!r} has no (?P<value>...) group")
        self.params, self._pattern = params, pattern
        self._split = re.compile(TERMINATORS[params.terminator])
        self._serial_module = serial
        self._serial: serial.Serial | None = None
        self._buffer = b""
        self._newest: tuple[ParsedLine, float] | None = None  # the newest complete line and its stamp
        self._drained_s = time.monotonic()
        self._open()

    def _open(self) -> None:
        self._serial = self._serial_module.Serial(self.params.port, self.params.baudrate, timeout=0)
        self._buffer, self._newest, self._drained_s = b"", None, time.monotonic()

    def read(self) -> RangeReading:
        """The newest streamed distance if it is fresh (or why there is none)."""
        p = self.params
        now = time.monotonic()
        try:
            if self._serial is None:
                self._open()
            assert self._serial is not None
            chunk = self._serial.read(self._serial.in_waiting or 1)
        except (OSError, self._serial_module.SerialException) as exc:
            self._close_port()
            return RangeReading(None, now, f"port lost: {exc}", answered=False)
        arrived_after, self._drained_s = self._drained_s, now
        dropped = self._take(chunk, arrived_after)
        if self._newest is None:
            return RangeReading(None, now, dropped or "no line received yet", answered=False)
        line, stamp = self._newest
        if now - stamp > p.max_age_s:
            return RangeReading(None, now, f"stale: last line {now - stamp:.3f} s old", answered=False)
        if line.value is None:
            return RangeReading(None, stamp, line.reason, answered=False)
        return validated_range(line.value * p.scale_m, stamp, p.min_m, p.max_m)

    def _take(self, chunk: bytes, stamp: float) -> str:
        """Split what arrived into lines; keep the newest; bound the unfinished rest. Returns what was dropped."""
        *lines, rest = self._split.split(self._buffer + chunk)
        for line in lines:
            if line.strip():
                self._newest = (parse_distance_line(line, self._pattern), stamp)
        if len(rest) > self.params.max_line_bytes:
            self._buffer = b""
            self._newest = (ParsedLine(None, f"{len(rest)} bytes without a line end dropped"), stamp)
            return "line too long"
        self._buffer = rest
        return ""

    def _close_port(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except (OSError, self._serial_module.SerialException):
                pass
        self._serial = None

    def close(self) -> None:
        """Release the serial port."""
        self._close_port()
