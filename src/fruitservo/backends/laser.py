"""RS485 laser distance sensors: a Modbus RTU client (pymodbus) and a plain serial ASCII line reader.

Both implement ``RangeSensor``. A timeout, a CRC error, a Modbus exception, an out-of-range or
stale value gives a reading without a distance and with its reason, never a made-up distance.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

from fruitservo.backends.protocols import RangeReading, validated_range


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


class ModbusLaser:
    """Polls a distance register over Modbus RTU."""

    def __init__(self, params: ModbusLaserParams) -> None:
        from pymodbus import FramerType
        from pymodbus.client import ModbusSerialClient

        if params.registers not in (1, 2):
            raise ValueError(f"registers = {params.registers}: a distance fills 1 or 2 registers")
        self.params = params
        self._client = ModbusSerialClient(
            params.port, framer=FramerType.RTU, baudrate=params.baudrate, parity=params.parity,
            stopbits=params.stopbits, timeout=params.timeout_s, retries=0,
        )
        self._client.connect()

    def read(self) -> RangeReading:
        """One polled distance (or why there is none)."""
        from pymodbus.exceptions import ModbusException

        p = self.params
        stamp = time.monotonic()
        read = self._client.read_input_registers if p.input_registers else self._client.read_holding_registers
        try:
            response = read(p.register, count=p.registers, device_id=p.unit_id)
        except ModbusException as exc:  # timeouts and bad frames (CRC) end up here
            return RangeReading(None, stamp, f"no valid reply: {exc}")
        if response.isError():
            return RangeReading(None, stamp, f"Modbus exception reply: {response}")
        if time.monotonic() - stamp > p.max_age_s:
            return RangeReading(None, stamp, f"stale: the reply took {time.monotonic() - stamp:.3f} s")
        words = list(response.registers)
        if len(words) != p.registers:
            return RangeReading(None, stamp, f"expected {p.registers} registers, got {len(words)}")
        raw = words[0] if p.registers == 1 else (words[0] << 16) | words[1]
        bits = 16 * p.registers
        if p.signed and raw >= 1 << (bits - 1):
            raw -= 1 << bits
        return validated_range(raw * p.scale_m, stamp, p.min_m, p.max_m)

    def close(self) -> None:
        """Release the serial port."""
        self._client.close()


@dataclass(frozen=True, slots=True, kw_only=True)
class AsciiLaserParams:
    """A sensor that streams text lines such as ``D=0123.4mm``: the first number in a line is the distance."""

    port: str
    baudrate: int = 115200
    scale_m: float = 0.001       # metres per unit of the number in the line
    min_m: float = 0.005
    max_m: float = 1.0
    max_age_s: float = 0.1       # a line older than this is stale
    pattern: str = r"[-+]?\d+(?:\.\d+)?"


class AsciiLaser:
    """Reads the newest complete line from a streaming serial sensor."""

    def __init__(self, params: AsciiLaserParams) -> None:
        import serial

        self.params = params
        self._serial = serial.Serial(params.port, params.baudrate, timeout=0)
        self._buffer = b""
        self._last: tuple[float, float] | None = None  # (value, stamp) of the newest good line
        self._number = re.compile(params.pattern)

    def read(self) -> RangeReading:
        """The newest streamed distance if it is fresh (or why there is none)."""
        p = self.params
        now = time.monotonic()
        self._buffer += self._serial.read(self._serial.in_waiting or 1)
        *lines, self._buffer = self._buffer.split(b"\n")
        bad = ""
        for line in lines:
            match = self._number.search(line.decode("ascii", errors="replace"))
            if match:
                self._last = (float(match.group()) * p.scale_m, now)
            elif line.strip():
                bad = f"unparsable line {line[:40]!r}"
        if self._last is None:
            return RangeReading(None, now, bad or "no line received yet")
        value, stamp = self._last
        if now - stamp > p.max_age_s:
            return RangeReading(None, now, f"stale: last line {now - stamp:.3f} s old")
        return validated_range(value, stamp, p.min_m, p.max_m)

    def close(self) -> None:
        """Release the serial port."""
        self._serial.close()
