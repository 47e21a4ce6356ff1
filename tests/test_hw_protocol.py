"""The bridge protocol: framing, messages, the shared vectors (Python and the firmware's C++),
the link over pyserial's loop://, and the device's state machine."""

from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

import pytest
import serial

from hardware.device import BridgeDevice
from hardware.framing import FrameError, FrameSplitter, cobs_decode, cobs_encode, crc16, frame, unframe
from hardware.link import Link
from hardware.protocol import (NO_TICK, Command, Fault, FaultCode, Flags, Hello, Info, ProtocolError, Sample, Start,
                               Status, Stop, decode, encode, payload)

FIRMWARE = Path(__file__).resolve().parents[1] / "hardware" / "firmware"
VECTORS = FIRMWARE / "protocol_vectors.txt"
TYPES = {c.__name__: c for c in (Hello, Start, Stop, Command, Info, Sample, Status, Fault)}


def vectors(kind: str):
    for line in VECTORS.read_text().splitlines():
        if line.startswith(kind + " "):
            yield line.split()[1:]


def test_crc_is_ccitt_false():
    # the CRC catalogue's check value for CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF)
    assert crc16(b"123456789") == 0x29B1
    for data, want in vectors("crc"):
        assert crc16(bytes.fromhex("" if data == "-" else data)) == int(want, 16)


def test_cobs_matches_the_reference_examples_and_round_trips():
    # the examples of the COBS paper / Wikipedia, as in the shared vectors
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(bytes(range(1, 256))) == b"\xff" + bytes(range(1, 255)) + b"\x02\xff"
    for raw, enc in vectors("cobs"):
        assert cobs_encode(bytes.fromhex(raw)).hex() == enc
        assert cobs_decode(bytes.fromhex(enc)).hex() == raw
        assert 0 not in bytes.fromhex(enc)


def parse_frame_line(fields: list[str]):
    name, kv = fields[0], dict(f.split("=", 1) for f in fields[1:])
    cls, seq, wire = TYPES[name], int(kv.pop("seq")), bytes.fromhex(kv.pop("wire"))
    values = {k: (float(v) if "." in v else int(v)) for k, v in kv.items()}
    return cls(**values), seq, wire


@pytest.mark.parametrize("fields", list(vectors("frame")), ids=lambda f: f"{f[0]}-{f[1]}")
def test_messages_encode_and_decode_as_the_vectors_say(fields):
    msg, seq, wire = parse_frame_line(fields)
    assert encode(msg, seq) == wire
    got, got_seq = decode(unframe(wire[:-1]))
    assert got_seq == seq and type(got) is type(msg)
    for name, value in vars(msg).items():   # floats compare as float32 (the wire's precision)
        want = struct.unpack("<f", struct.pack("<f", value))[0] if isinstance(value, float) else value
        assert getattr(got, name) == want


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed")
def test_firmware_protocol_code_passes_the_same_vectors(tmp_path):
    exe = tmp_path / "test_protocol"
    build = subprocess.run(["g++", "-std=c++11", "-O1", "-Wall", "-Wextra", "-Werror",
                            f"-I{FIRMWARE / 'srarm_bridge'}", str(FIRMWARE / "srarm_bridge" / "protocol.cpp"),
                            str(FIRMWARE / "test" / "test_protocol.cpp"), "-o", str(exe)],
                           capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe), str(VECTORS)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip().endswith(" 0 failed")


def test_every_single_bit_flip_of_a_frame_is_rejected():
    wire = encode(Sample(41, 1.25, -2.5, 40, 1, 0), 7)
    good = encode(Sample(42, 1.30, -2.5, 41, 1, 0), 8)
    for bit in range(len(wire) * 8):
        damaged = bytearray(wire)
        damaged[bit // 8] ^= 1 << (bit % 8)
        splitter = FrameSplitter()
        accepted = []
        for chunk in splitter.feed(bytes(damaged) + good):
            try:
                accepted.append(decode(unframe(chunk)))
            except (FrameError, ProtocolError):
                pass
        # the damaged frame is never accepted; the next good one is unless the delimiter itself flipped
        assert all(seq == 8 for _, seq in accepted)
        if bit // 8 != len(wire) - 1:
            assert len(accepted) == 1


def test_malformed_payloads_are_refused():
    with pytest.raises(ProtocolError, match="version 2, expected 1"):
        decode(bytes([2, Start.TYPE, 0, 0]))
    with pytest.raises(ProtocolError, match="unknown message type 0x55"):
        decode(bytes([1, 0x55, 0, 0]))
    with pytest.raises(ProtocolError, match="Command body of 4 bytes, expected 8"):
        decode(payload(Start(), 0)[:1] + bytes([Command.TYPE, 0, 0, 1, 2, 3, 4]))
    with pytest.raises(FrameError, match="CRC mismatch"):
        unframe(cobs_encode(b"\x01\x02\x00\x00\x12\x34"))
    with pytest.raises(FrameError, match="too short"):
        unframe(b"\x01")
    with pytest.raises(FrameError, match="exceeds"):
        frame(bytes(300))


def test_splitter_resynchronises_after_garbage_and_overlong_chunks():
    sp = FrameSplitter(max_chunk=16)
    chunks = list(sp.feed(b"\x01" * 40 + b"\x00" + b"\x00\x00" + frame(b"abc")))
    assert sp.overflows == 1 and [unframe(c) for c in chunks] == [b"abc"]


def test_link_over_pyserial_loop_counts_losses_by_sequence():
    port = serial.serial_for_url("loop://", timeout=0.01)
    link = Link(port, name="loop")
    for i in range(5):
        link.send(Command(i, 0.5 * i))
    link._tx_seq += 3                 # three frames "lost" on the way
    link.send(Command(9, 4.5))
    port.write(b"\x05garbage\x00")    # a chunk that is not a frame
    got = [link.receive(0.2) for _ in range(6)]
    assert [m.for_tick for m, _ in got] == [0, 1, 2, 3, 4, 9]
    assert [gap for _, gap in got] == [0, 0, 0, 0, 0, 3]
    assert link.receive(0.01) is None
    assert link.stats.frames == 6 and link.stats.lost == 3 and link.stats.bad_frames == 1
    link.close()


class FrontEnd:
    def __init__(self) -> None:
        self.y, self.applied = 0.5, []

    def sample(self):
        return self.y

    def apply(self, v):
        self.applied.append(v)


def device() -> tuple[BridgeDevice, FrontEnd, list]:
    fe, out = FrontEnd(), []
    splitter = FrameSplitter()

    def send(wire):
        out.extend(decode(unframe(c))[0] for c in splitter.feed(wire))

    return BridgeDevice(fe, send=send, period_us=1000, watchdog_ms=5), fe, out


def test_device_state_machine_hello_start_command_stop():
    dev, fe, out = device()
    host = Link(serial.serial_for_url("loop://"))  # only for numbering host frames
    dev.receive(encode(Hello(1000, 5), 0))
    assert out[-1] == Info(1, 0, 1000, 5, 12, 12, 10000)
    dev.on_tick()
    assert len(out) == 1                          # nothing streams before Start
    dev.receive(encode(Command(0, 3.0), 1))
    assert dev.output == 0.0                      # commands are refused before Start
    dev.receive(encode(Start(), 2))
    dev.on_tick()
    s0 = out[-1]
    assert isinstance(s0, Sample) and s0.tick == 0 and s0.ain == 0.5 and s0.cmd_tick == NO_TICK
    assert s0.flags & Flags.OUTPUT_ENABLED
    dev.receive(encode(Command(0, 2.5), 3))
    assert fe.applied[-1] == 2.5                  # applied on arrival
    dev.on_tick()
    assert out[-1].tick == 1 and out[-1].aout == 2.5 and out[-1].cmd_tick == 0
    assert not out[-1].flags & Flags.COMMAND_LATE
    dev.on_tick()                                 # no command for tick 1: late
    assert out[-1].flags & Flags.COMMAND_LATE
    dev.receive(encode(Command(2, 99.0), 5))      # seq 4 lost; the value is clamped to full scale
    assert dev.output == 10.0 and dev.stats.rx_lost == 1
    dev.receive(encode(Stop(), 6))
    assert isinstance(out[-1], Status) and out[-1].aout == 0.0 and fe.applied[-1] == 0.0
    host.close()


def test_device_watchdog_sets_zero_volts_and_latches_until_start():
    dev, fe, out = device()
    dev.receive(encode(Start(), 0))
    dev.on_tick()
    dev.receive(encode(Command(0, 4.0), 1))
    for _ in range(6):
        dev.on_tick()
    assert dev.watchdog_tripped and dev.output == 0.0 and fe.applied[-1] == 0.0
    assert any(isinstance(m, Fault) and m.code == FaultCode.WATCHDOG for m in out)
    assert out[-1].flags & Flags.WATCHDOG and not out[-1].flags & Flags.OUTPUT_ENABLED
    dev.receive(encode(Command(7, 4.0), 2))
    assert dev.output == 0.0                      # latched
    dev.receive(encode(Start(), 3))
    dev.receive(encode(Command(0, 1.0), 4))
    assert dev.output == 1.0 and not dev.watchdog_tripped


def test_device_answers_another_protocol_version_with_a_fault():
    dev, _, out = device()
    bad = bytearray(payload(Start(), 0))
    bad[0] = 9
    dev.receive(frame(bytes(bad)))
    assert out == [Fault(FaultCode.BAD_VERSION, 0)] and dev.stats.rx_bad == 1


# -- the firmware sketch itself, on the host ----------------------------------------------------
def _adc_volts(code: int) -> float:
    """The sketch's adc_read() in float32, operation by operation."""
    import numpy as np

    f = np.float32
    return float((f(code) / f(4095.0) * f(3.3) - f(1.65)) / f(0.165))


class _ADC:
    def __init__(self) -> None:
        self.code = 2048

    def sample(self) -> float:
        return _adc_volts(self.code)

    def apply(self, volts: float) -> None:
        pass


def _script() -> list[tuple]:
    """Hello (one asking more than the watchdog's bound), Start, commands, a late one, a lost and a corrupt frame, the watchdog, a Start
    again, a sensor at the rail (open wiper) until the fault, an overrun, Stop."""
    seq = iter(range(1000))
    steps: list[tuple] = [("rx", encode(Hello(1000, 65535), next(seq))),   # held to WATCHDOG_MS_MAX
                          ("rx", encode(Hello(1000, 5), next(seq))), ("tick", 2048, 1),
                          ("rx", encode(Start(), next(seq)))]
    for k in range(6):
        steps.append(("tick", 2048 + 300 * k, 1))
        if k != 3:
            steps.append(("rx", encode(Command(k, 0.5 * k - 1.0), next(seq))))
    next(seq)                                                            # a frame lost on the way
    bad = bytearray(encode(Command(6, 1.0), next(seq)))
    bad[3] ^= 0x10
    steps += [("rx", bytes(bad)), ("tick", 3000, 1), ("rx", encode(Command(6, 99.0), next(seq)))]
    steps += [("tick", 3000, 1)] * 8                                     # no commands: the watchdog
    steps.append(("rx", encode(Command(20, 2.0), next(seq))))           # latched: ignored
    steps.append(("rx", encode(Start(), next(seq))))
    for k in range(30):                                                  # the wiper opens at k = 5
        steps.append(("tick", 3100 if k < 5 else (4095 if k % 7 else 4094), 1))
        steps.append(("rx", encode(Command(k, 1.5), next(seq))))
    steps += [("tick", 1000, 3), ("rx", encode(Stop(), next(seq))), ("tick", 1000, 1)]
    return steps


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed")
def test_the_firmware_sketch_and_device_py_send_the_same_bytes(tmp_path):
    """srarm_bridge.ino compiled for the host (firmware/test/sketch_host.cpp, Arduino calls
    stubbed) and hardware/device.py run the same script; every frame each sends is compared
    byte for byte, and the ENABLE relay with the device's `enabled`. Covers Start, commands
    (clamped), late and lost frames, the watchdog, and the sensor fault of an ADC at its rail."""
    exe = tmp_path / "sketch_host"
    build = subprocess.run(["g++", "-std=c++11", "-O1", "-Wall", "-Wextra", "-Werror",
                            f"-I{FIRMWARE / 'test' / 'arduino_stub'}", f"-I{FIRMWARE / 'srarm_bridge'}",
                            str(FIRMWARE / "srarm_bridge" / "protocol.cpp"), str(FIRMWARE / "test" / "sketch_host.cpp"),
                            "-o", str(exe)], capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stderr
    steps = _script()
    lines = "".join(f"rx {s[1].hex()}\n" if s[0] == "rx" else f"tick {s[1]} {s[2]}\n" for s in steps)
    run = subprocess.run([str(exe)], input=lines, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    out = run.stdout.splitlines()
    fw_tx, fw_enable = [bytes.fromhex(x[3:]) for x in out[0::2]], [x == "enable 1" for x in out[1::2]]

    sent: list[bytes] = []
    adc = _ADC()
    dev = BridgeDevice(adc, send=sent.append)
    kinds = []
    for i, step in enumerate(steps):
        sent.clear()
        if step[0] == "rx":
            dev.receive(step[1])
        else:
            adc.code = step[1]
            dev.on_tick(skipped=step[2] - 1) if dev.started else None
        assert b"".join(sent) == fw_tx[i], f"step {i} {step[0]}: device.py {b''.join(sent).hex()} vs {fw_tx[i].hex()}"
        assert dev.enabled == fw_enable[i], f"step {i}"
        kinds += [decode(unframe(c))[0] for c in FrameSplitter().feed(b"".join(sent))]
    faults = [m.code for m in kinds if isinstance(m, Fault)]
    assert faults == [FaultCode.WATCHDOG, FaultCode.SENSOR, FaultCode.WATCHDOG]   # commands refused after it
    samples = [m for m in kinds if type(m) is Sample]
    assert any(m.flags & Flags.SENSOR_FAULT for m in samples) and any(m.flags & Flags.OVERRUN for m in samples)
    assert any(m.flags & Flags.RX_ERROR for m in samples) and any(m.flags & Flags.COMMAND_LATE for m in samples)
    assert dev.stats.sensor_faults == 1 and not dev.enabled


def test_device_sensor_fault_after_n_samples_at_a_rail_latches_until_start():
    dev, fe, out = device()
    dev.sensor_fault_samples = 4
    dev.receive(encode(Start(), 0))
    fe.y = 10.0                     # an open wiper pulled to the positive rail
    for k in range(3):
        dev.on_tick()
        dev.receive(encode(Command(k, 2.0), k + 1))
    assert not dev.sensor_fault and dev.output == 2.0
    fe.y = 9.9                      # a reading off the rail restarts the count
    dev.on_tick()
    fe.y = -10.0
    for k in range(4):
        dev.on_tick()
    assert dev.sensor_fault and dev.output == 0.0 and fe.applied[-1] == 0.0
    assert [m for m in out if isinstance(m, Fault)] == [Fault(FaultCode.SENSOR, dev.tick)]
    assert out[-1].flags & Flags.SENSOR_FAULT and not out[-1].flags & Flags.OUTPUT_ENABLED
    fe.y = 0.5
    dev.on_tick()
    dev.receive(encode(Command(dev.tick, 3.0), 10))
    assert dev.output == 0.0 and out[-1].flags & Flags.SENSOR_FAULT   # latched
    dev.receive(encode(Start(), 11))
    dev.receive(encode(Command(0, 1.0), 12))
    assert dev.output == 1.0 and not dev.sensor_fault
