"""Hostile peers for both laser drivers over socat pty pairs: error lines, garbage, wrong terminators,
Modbus replies of the wrong function code or length, a port that vanishes. No reading may carry a
distance the sensor did not send, nothing may raise, and a good reading after every fault is read."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import threading
import time

import numpy as np
import pytest
import serial

from fruitservo.backends.laser import AsciiLaser, AsciiLaserParams, ModbusLaser, ModbusLaserParams

pytestmark = pytest.mark.skipif(shutil.which("socat") is None, reason="socat (Debian package) is needed")


class PtyPair:
    """Two linked pseudo-terminals from socat; ``restart`` makes them vanish and come back."""

    def __init__(self, folder) -> None:
        self.a, self.b = str(folder / "ttyA"), str(folder / "ttyB")
        self.proc: subprocess.Popen | None = None
        self.start()

    def start(self) -> None:
        self.proc = subprocess.Popen(["socat", f"pty,raw,echo=0,link={self.a}", f"pty,raw,echo=0,link={self.b}"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 5
        while not (os.path.exists(self.a) and os.path.exists(self.b)) and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.05)

    def stop(self) -> None:
        assert self.proc is not None
        self.proc.terminate()
        self.proc.wait()
        deadline = time.monotonic() + 5
        while (os.path.lexists(self.a) or os.path.lexists(self.b)) and time.monotonic() < deadline:
            time.sleep(0.01)


@pytest.fixture
def ptys(tmp_path):
    pair = PtyPair(tmp_path)
    yield pair
    pair.stop()


# --- ASCII ----------------------------------------------------------------------------------------

ERROR_LINES = [b"E255", b"Err 15: out of range", b"ERR", b"E", b"-E-", b"ERROR 3", b"D=----", b"D=", b"out of range",
               b"312.5.5", b"3e2", b"312,5", b"12 34", b"D=12mmm", b"0x1F4", b"nan", b"inf", b"D=+-3", b"\x00\x00312",
               b"312\x00", b"\xff\xfe\xfd", b"D=312.5mm D=100.0mm", b"D=312.5m m"]


def _hostile_line(rng: np.random.Generator) -> bytes:
    roll = rng.random()
    if roll < 0.5:
        return ERROR_LINES[rng.integers(len(ERROR_LINES))]
    if roll < 0.8:  # random bytes without line ends, one of them not ASCII (so never a distance in any grammar)
        noise = bytes(b for b in rng.integers(0, 256, rng.integers(1, 30)).astype(np.uint8).tobytes() if b not in b"\r\n")
        return noise + bytes([int(rng.integers(128, 256))])
    if roll < 0.9:
        return b"9" * int(rng.integers(400, 900))  # a number too long to be a reading, or no line end in time
    return b"D=" + f"{rng.uniform(1001, 99999):.1f}".encode() + b"mm"  # a real number, outside the sensor's range


def _wait_change(laser, before, deadline_s: float = 1.0):
    """Read until the reading differs from ``before`` (bytes through socat take a moment)."""
    end = time.monotonic() + deadline_s
    reading = laser.read()
    while (reading.range_m, reading.reason) == before and time.monotonic() < end:
        time.sleep(0.002)
        reading = laser.read()
    return reading


def hostile_ascii(ptys: PtyPair, lines: int, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    laser = AsciiLaser(AsciiLaserParams(port=ptys.b, max_age_s=2.0, max_line_bytes=128))
    counts = {"hostile": 0, "made_up": 0, "recovered": 0}
    with open(ptys.a, "wb", buffering=0) as writer:
        last = (None, "no line received yet")
        for k in range(lines):
            ending = (b"\n", b"\r", b"\r\n")[k % 3]  # every terminator the sensor may use
            writer.write(_hostile_line(rng) + ending)
            reading = _wait_change(laser, last)
            counts["hostile"] += 1
            counts["made_up"] += reading.range_m is not None
            good_mm = 100.0 + (k % 5000) * 0.1
            writer.write(f"D={good_mm:06.1f}mm".encode() + ending)
            reading = _wait_change(laser, (reading.range_m, reading.reason))
            counts["recovered"] += reading.range_m is not None and abs(reading.range_m - good_mm / 1000) < 1e-9
            last = (reading.range_m, reading.reason)
    laser.close()
    return counts


def test_ascii_cr_only_lines_are_parsed_and_the_buffer_stays_bounded(ptys):
    laser = AsciiLaser(AsciiLaserParams(port=ptys.b, max_age_s=1.0, max_line_bytes=64))
    with open(ptys.a, "wb", buffering=0) as writer:
        writer.write(b"D=0250.0mm\r")
        assert _wait_change(laser, (None, "no line received yet")).range_m == pytest.approx(0.25)
        for _ in range(50):
            writer.write(b"x" * 100)  # no line end, ever
        time.sleep(0.05)
        reading = _wait_change(laser, (0.25, ""))
        assert reading.range_m is None and "without a line end" in reading.reason
        assert len(laser._buffer) <= 64
    laser.close()


def test_ascii_newest_line_wins_and_a_line_that_waited_is_stale(ptys):
    laser = AsciiLaser(AsciiLaserParams(port=ptys.b, max_age_s=0.15))
    with open(ptys.a, "wb", buffering=0) as writer:
        writer.write(b"D=0300.0mm\nErr 15: out of range\n")  # an error after a distance, one chunk
        reading = _wait_change(laser, (None, "no line received yet"))
        assert reading.range_m is None and "not a distance line" in reading.reason
        laser.read()
        writer.write(b"D=0300.0mm\n")
        time.sleep(0.5)  # the line sits in the OS buffer, nobody reads
        reading = laser.read()
        assert reading.range_m is None and "stale" in reading.reason
    laser.close()


def test_ascii_port_that_vanishes_is_reported_and_reopened(ptys):
    laser = AsciiLaser(AsciiLaserParams(port=ptys.b, max_age_s=1.0))
    with open(ptys.a, "wb", buffering=0) as writer:
        writer.write(b"D=0200.0mm\n")
        assert _wait_change(laser, (None, "no line received yet")).range_m == pytest.approx(0.2)
    ptys.stop()
    reasons = [laser.read().reason for _ in range(3)]
    assert any("port lost" in r for r in reasons)
    ptys.start()
    reading = laser.read()  # reopened, within max_age_s of the last line: that line is from before the loss
    assert reading.range_m is None and reading.reason == "no line received yet"
    with open(ptys.a, "wb", buffering=0) as writer:
        for _ in range(200):
            writer.write(b"D=0210.0mm\n")
            time.sleep(0.005)
            reading = laser.read()
            if reading.range_m is not None:
                break
        assert reading.range_m == pytest.approx(0.21)
    laser.close()


# --- Modbus RTU -----------------------------------------------------------------------------------

def crc16(data: bytes) -> bytes:
    """Modbus CRC-16 (polynomial 0xA001, initial 0xFFFF), low byte first: written here from the standard."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return struct.pack("<H", crc)


def frame(body: bytes) -> bytes:
    return body + crc16(body)


UNIT = 3


def _flip_last(data: bytes) -> bytes:
    return data[:-1] + bytes([data[-1] ^ 0xFF])


def hostile_reply(rng: np.random.Generator, value: int) -> bytes:
    """A reply to a read of one holding register that must not give a distance."""
    data = struct.pack(">H", value)
    kinds = [
        lambda: frame(bytes([UNIT, 3, 3]) + data + b"\x01"),            # byte count 3 for one register
        lambda: frame(bytes([UNIT, 3, 4]) + data + data),               # byte count 4
        lambda: frame(bytes([UNIT, 3, 1, data[0]])),                    # byte count 1
        lambda: frame(bytes([UNIT, 3, 0])),                             # byte count 0
        lambda: frame(bytes([UNIT, 4, 2]) + data),                      # function 4 reply to a function 3 request
        lambda: frame(bytes([UNIT, 6]) + struct.pack(">H", 4) + data),  # a function-6 echo
        lambda: frame(bytes([UNIT, 16]) + struct.pack(">HH", 4, 1)),    # a function-16 reply
        lambda: frame(bytes([UNIT, 0x83, 2])),                          # exception: illegal address
        lambda: frame(bytes([UNIT + 2, 3, 2]) + data),                  # another unit's reply
        lambda: _flip_last(frame(bytes([UNIT, 3, 2]) + data)),          # CRC wrong
        lambda: frame(bytes([UNIT, 3, 2]) + data)[:4],                  # cut short
        lambda: rng.integers(0, 256, int(rng.integers(1, 12))).astype(np.uint8).tobytes(),  # garbage
        lambda: b"",                                                    # silence
    ]
    return kinds[int(rng.integers(len(kinds)))]()


class RawModbusPeer:
    """Answers each 8-byte request on its end of the pair with whatever ``reply`` returns."""

    def __init__(self, port: str) -> None:
        self.serial = serial.Serial(port, 19200, timeout=0.02)
        self.reply = lambda request: b""
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            request = self.serial.read(8)
            if len(request) == 8:
                self.serial.write(self.reply(request))

    def close(self) -> None:
        self._stop.set()
        self.thread.join(2)
        self.serial.close()


def hostile_modbus(ptys: PtyPair, frames: int, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    peer = RawModbusPeer(ptys.a)
    laser = ModbusLaser(ModbusLaserParams(port=ptys.b, baudrate=19200, unit_id=UNIT, register=4, scale_m=0.0001,
                                          min_m=0.01, max_m=0.8, timeout_s=0.05, max_age_s=0.5))
    counts = {"hostile": 0, "made_up": 0, "recovered": 0}
    try:
        for k in range(frames):
            value = 1000 + k
            bad = hostile_reply(rng, value)
            peer.reply = lambda request, bad=bad: bad
            reading = laser.read()
            counts["hostile"] += 1
            counts["made_up"] += reading.range_m is not None
            good = frame(bytes([UNIT, 3, 2]) + struct.pack(">H", value))
            peer.reply = lambda request, good=good: good
            reading = laser.read()
            counts["recovered"] += reading.range_m is not None and abs(reading.range_m - value * 1e-4) < 1e-12
    finally:
        laser.close()
        peer.close()
    return counts


def test_modbus_port_that_vanishes_is_reported_and_reconnected(ptys):
    peer = RawModbusPeer(ptys.a)
    good = frame(bytes([UNIT, 3, 2]) + struct.pack(">H", 2000))
    peer.reply = lambda request: good
    laser = ModbusLaser(ModbusLaserParams(port=ptys.b, baudrate=19200, unit_id=UNIT, register=4, scale_m=0.0001,
                                          min_m=0.01, max_m=0.8, timeout_s=0.05, max_age_s=0.5))
    assert laser.read().range_m == pytest.approx(0.2)
    peer.close()
    ptys.stop()
    readings = [laser.read() for _ in range(3)]
    assert all(r.range_m is None and r.reason for r in readings)
    ptys.start()
    peer = RawModbusPeer(ptys.a)
    peer.reply = lambda request: good
    reading = laser.read()
    for _ in range(50):
        if reading.range_m is not None:
            break
        time.sleep(0.05)
        reading = laser.read()
    assert reading.range_m == pytest.approx(0.2)
    laser.close()
    peer.close()


@pytest.mark.parametrize(("peer", "count", "seed"), [
    pytest.param(hostile_ascii, 150, 1, id="ascii"),
    pytest.param(hostile_ascii, 600, 2, id="ascii-600", marks=pytest.mark.slow),
    pytest.param(hostile_modbus, 150, 3, id="modbus"),
    pytest.param(hostile_modbus, 600, 4, id="modbus-600", marks=pytest.mark.slow),
])
def test_hostile_input_gives_no_distance_and_the_next_good_reading_is_read(ptys, peer, count, seed):
    counts = peer(ptys, count, seed)
    print(f"\n{peer.__name__}: {counts}")
    assert counts == {"hostile": count, "made_up": 0, "recovered": count}
