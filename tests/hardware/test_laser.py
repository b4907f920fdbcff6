"""The RS485 laser drivers against real peers over pseudo-terminal pairs made by socat:
pymodbus's own Modbus RTU server, and a plain writer of ASCII lines."""

import asyncio
import shutil
import subprocess
import threading
import time

import pytest

from fruitservo.backends.laser import AsciiLaser, AsciiLaserParams, ModbusLaser, ModbusLaserParams

pytestmark = pytest.mark.skipif(shutil.which("socat") is None, reason="socat (Debian package) is needed")


@pytest.fixture
def pty_pair(tmp_path):
    a, b = tmp_path / "ttyA", tmp_path / "ttyB"
    proc = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 5
    while not (a.exists() and b.exists()) and time.monotonic() < deadline:
        time.sleep(0.02)
    yield str(a), str(b)
    proc.terminate()
    proc.wait()


class ModbusPeer:
    """pymodbus's RTU server on one end of the pair, in its own thread and event loop."""

    def __init__(self, port: str) -> None:
        self.corrupt = False
        self.port = port
        self.loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self.thread = threading.Thread(target=self.loop.run_until_complete, args=(self._serve(),), daemon=True)
        self.thread.start()
        assert self._ready.wait(5)
        time.sleep(0.2)

    async def _serve(self) -> None:
        from pymodbus import FramerType
        from pymodbus.server import ModbusSerialServer
        from pymodbus.simulator import DataType, SimData, SimDevice

        device = SimDevice(3, simdata=[SimData(0, count=16, values=0, datatype=DataType.REGISTERS)])
        self.server = ModbusSerialServer(device, framer=FramerType.RTU, port=self.port, baudrate=19200,
                                         trace_packet=self._trace)
        self._ready.set()
        await self.server.serve_forever()

    def _trace(self, sending: bool, data: bytes) -> bytes:
        if sending and self.corrupt and len(data) > 2:
            return data[:-1] + bytes([data[-1] ^ 0xFF])  # flip the CRC's last byte
        return data

    def set_registers(self, address: int, values: list[int]) -> None:
        """Set holding registers (function 3) through the server's own API."""
        asyncio.run_coroutine_threadsafe(self.server.async_setValues(3, 3, address, values), self.loop).result(5)

    def stop(self) -> None:
        asyncio.run_coroutine_threadsafe(self.server.shutdown(), self.loop).result(5)
        self.thread.join(5)


def test_modbus_distances_timeouts_crc_errors_and_range(pty_pair):
    server_port, client_port = pty_pair
    peer = ModbusPeer(server_port)
    params = ModbusLaserParams(port=client_port, baudrate=19200, unit_id=3, register=4, scale_m=0.0001,
                               min_m=0.01, max_m=0.8, timeout_s=0.2, max_age_s=0.5)
    laser = ModbusLaser(params)
    try:
        peer.set_registers(4, [2345])
        reading = laser.read()
        assert reading.range_m == pytest.approx(0.2345) and reading.reason == ""

        peer.set_registers(4, [9000])  # 0.9 m: beyond the sensor's 0.8 m
        reading = laser.read()
        assert reading.range_m is None and "out of range" in reading.reason

        peer.set_registers(4, [50])    # 5 mm: under its 10 mm
        assert laser.read().range_m is None

        peer.corrupt = True
        reading = laser.read()
        assert reading.range_m is None and reading.reason
        peer.corrupt = False

        wrong_unit = ModbusLaser(ModbusLaserParams(port=client_port, baudrate=19200, unit_id=9, timeout_s=0.2))
        reading = wrong_unit.read()  # nobody answers for unit 9: a timeout
        assert reading.range_m is None and "no valid reply" in reading.reason
        wrong_unit.close()

        peer.set_registers(4, [1234])
        assert laser.read().range_m == pytest.approx(0.1234)  # the link recovers after the faults
    finally:
        laser.close()
        peer.stop()


def test_modbus_32_bit_register_pair(pty_pair):
    server_port, client_port = pty_pair
    peer = ModbusPeer(server_port)
    laser = ModbusLaser(ModbusLaserParams(port=client_port, baudrate=19200, unit_id=3, register=0, registers=2,
                                          scale_m=1e-6, timeout_s=0.2, max_age_s=0.5))
    try:
        peer.set_registers(0, [0x0005, 0x5730])  # 0x55730 = 350000 um
        assert laser.read().range_m == pytest.approx(0.35)
    finally:
        laser.close()
        peer.stop()


def test_ascii_lines_parsed_stale_and_garbled(pty_pair):
    writer_port, reader_port = pty_pair
    laser = AsciiLaser(AsciiLaserParams(port=reader_port, max_age_s=0.15))
    with open(writer_port, "wb", buffering=0) as writer:
        assert "no line" in laser.read().reason
        writer.write(b"D=0312.5mm\r\n")
        time.sleep(0.05)
        assert laser.read().range_m == pytest.approx(0.3125)
        time.sleep(0.3)
        reading = laser.read()
        assert reading.range_m is None and "stale" in reading.reason
        writer.write(b"ERR\n")
        time.sleep(0.05)
        assert laser.read().range_m is None
        writer.write(b"D=1500.0mm\n")
        time.sleep(0.05)
        assert "out of range" in laser.read().reason
    laser.close()
