"""Independent decoder for the hal cross-check test (run with Debian's /usr/bin/python3).

Usage: decode_frames.py DBC FRAMES_FILE
FRAMES_FILE: one frame per line, "ID_HEX DATA_HEX". Prints one JSON list: per frame the physical
value of every signal as decoded by python3-canmatrix, plus "_crc8", the CRC-8 SAE J1850 of the
frame computed here from scratch (poly 0x1D, init 0xFF, xor-out 0xFF over id low byte, id high
byte and data bytes 0..6).
"""
import json
import sys

import canmatrix.formats


def crc8_j1850(data):
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def main():
    db = canmatrix.formats.loadp_flat(sys.argv[1])
    result = []
    with open(sys.argv[2]) as frames:
        for line in frames:
            if not line.strip():
                continue
            id_text, data_text = line.split()
            can_id = int(id_text, 16)
            data = bytes.fromhex(data_text)
            frame = db.frame_by_id(canmatrix.ArbitrationId(can_id))
            if frame is None:
                raise SystemExit("unknown id " + id_text)
            decoded = {name: float(sig.phys_value) for name, sig in frame.decode(data).items()}
            decoded["_crc8"] = crc8_j1850(bytes([can_id & 0xFF, (can_id >> 8) & 0xFF]) + data[:7])
            result.append(decoded)
    json.dump(result, sys.stdout)


if __name__ == "__main__":
    main()
