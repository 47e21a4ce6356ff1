"""Write protocol_vectors.txt (run once per protocol version; the file is then frozen).

  python hardware/firmware/make_vectors.py > hardware/firmware/protocol_vectors.txt

The CRC and COBS lines are independent anchors (the CRC catalogue's check value, the COBS
examples of Cheshire & Baker / Wikipedia); the frame lines pin the wire format of each
message so the Python and C++ implementations must agree byte for byte.
"""

from __future__ import annotations

import dataclasses

from hardware.framing import cobs_encode, crc16
from hardware.protocol import Command, Fault, Hello, Info, Sample, Start, Status, Stop, encode

CRC = [b"123456789", b"", b"\x00", b"\xff\xff", bytes(range(32))]
COBS = [b"\x00", b"\x00\x00", b"\x00\x11\x00", b"\x11\x22\x00\x33", b"\x11\x22\x33\x44", b"\x11\x00\x00\x00",
        bytes(range(1, 255)), bytes(range(0, 255)), bytes(range(1, 256)), bytes(range(2, 256)) + b"\x00",
        bytes(range(3, 256)) + b"\x00\x01"]
FRAMES = [(Hello(1000, 50), 0), (Start(), 1), (Stop(), 65535), (Command(41, 1.25), 7), (Command(0, -10.0), 256),
          (Info(1, 0, 1000, 50, 12, 12, 10000), 0), (Sample(41, 1.25, -2.5, 40, 0x01, 0), 7),
          (Sample(0, 0.0, 0.0, 0xFFFFFFFF, 0x03, 513), 0), (Status(1234567, -9.998, 0.0, 1234566, 0x00, 0), 300),
          (Fault(1, 77), 12)]


def main() -> None:
    print("# SR-ARM bridge protocol test vectors, version 1 (frozen; see make_vectors.py)")
    print("# crc  DATA_HEX CRC16_HEX            CRC-16/CCITT-FALSE")
    print("# cobs RAW_HEX ENCODED_HEX          COBS without the 0x00 delimiter ('-' = empty)")
    print("# frame TYPE seq=N field=value ... wire=HEX   the whole wire frame, delimiter included")
    for data in CRC:
        print(f"crc {data.hex() or '-'} {crc16(data):04x}")
    for raw in COBS:
        print(f"cobs {raw.hex()} {cobs_encode(raw).hex()}")
    for msg, seq in FRAMES:
        fields = " ".join(f"{f.name}={getattr(msg, f.name)!r}" for f in dataclasses.fields(msg))
        print(f"frame {type(msg).__name__} seq={seq}{' ' + fields if fields else ''} wire={encode(msg, seq).hex()}")


if __name__ == "__main__":
    main()
