"""Readers for the shared Motive capture: UDP payloads from a pcapng file, and the frames that
NaturalPoint's SampleClient printed for the same session (the ground truth)."""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

CAPTURE = Path(__file__).resolve().parents[2] / "shared" / "data" / "natnet" / "motive2.1-natnet3.0"


def udp_payloads(path: Path) -> list[tuple[int, int, bytes]]:
    """``(source port, destination port, payload)`` of every IPv4 UDP packet on Ethernet."""
    data = path.read_bytes()
    out = []
    pos = 0
    endian = "<"
    while pos + 12 <= len(data):
        btype, blen = struct.unpack_from(endian + "II", data, pos)
        if btype == 0x0A0D0D0A:  # section header: learn the byte order
            magic = data[pos + 8 : pos + 12]
            endian = "<" if magic == b"\x4d\x3c\x2b\x1a" else ">"
            blen = struct.unpack_from(endian + "I", data, pos + 4)[0]
        elif btype == 6:  # enhanced packet block
            caplen = struct.unpack_from(endian + "I", data, pos + 20)[0]
            frame = data[pos + 28 : pos + 28 + caplen]
            if len(frame) >= 14 + 20 and frame[12:14] == b"\x08\x00":
                ip = frame[14:]
                ihl = (ip[0] & 0xF) * 4
                frag = struct.unpack_from(">H", ip, 6)[0]
                if ip[9] == 17 and frag & 0x3FFF == 0:
                    sport, dport, ulen = struct.unpack_from(">HHH", ip, ihl)
                    out.append((sport, dport, bytes(ip[ihl + 8 : ihl + ulen])))
        if blen < 12:
            break
        pos += blen
    return out


@dataclass
class PrintedFrame:
    frame: int
    timestamp: str = ""
    system_latency: str = ""
    other_markers: list[tuple[str, str, str]] = field(default_factory=list)
    rigid_bodies: list[tuple[int, str, list[str]]] = field(default_factory=list)
    """(id, error, [x, y, z, qx, qy, qz, qw] as printed)"""
    labeled: list[tuple[int, int, int, int, int, str, tuple[str, str, str]]] = field(
        default_factory=list
    )
    """(model, marker, occluded, pc solved, model solved, size, pos)"""


_LABELED = re.compile(
    r"Labeled Marker \[ModelID=(\d+), MarkerID=(\d+), Occluded=(\d), PCSolved=(\d), "
    r"ModelSolved=(\d)\] \[size=([-\d.]+)\] \[pos=([-\d.]+),([-\d.]+),([-\d.]+)\]"
)


def printed_frames(path: Path) -> dict[int, PrintedFrame]:
    """The frames SampleClient printed, by frame number. Its threads interleave a few lines;
    those land in the frame being printed, which is where they belong anyway."""
    frames: dict[int, PrintedFrame] = {}
    cur: PrintedFrame | None = None
    lines = path.read_text(errors="replace").splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("FrameID : "):
            cur = frames.setdefault(int(line.split(":")[1]), PrintedFrame(int(line.split(":")[1])))
        elif cur is not None:
            if line.startswith("Timestamp : "):
                cur.timestamp = line.split(":")[1].strip()
            elif line.startswith("System latency : "):
                cur.system_latency = line.split(":")[1].split()[0]
            elif line.startswith("Other Marker ") and ":" in line:
                x, y, z = line.split(":")[1].split()
                cur.other_markers.append((x, y, z))
            elif line.startswith("Rigid Body [ID="):
                m = re.match(r"Rigid Body \[ID=(\d+)\s+Error=([-\d.]+)", line)
                assert m is not None
                j = i + 1
                while not re.match(r"^\s*-?\d", lines[j]):
                    j += 1
                cur.rigid_bodies.append((int(m.group(1)), m.group(2), lines[j].split()))
                i = j
            else:
                m = _LABELED.search(line)
                if m is not None:
                    g = m.groups()
                    cur.labeled.append(
                        (int(g[0]), int(g[1]), int(g[2]), int(g[3]), int(g[4]), g[5], g[6:9])
                    )
        i += 1
    return frames
