#!/usr/bin/env python3
"""Writes the seed inputs of the transport fuzz targets into fuzz/seeds/<target>/: one valid
request of each shape the parser reads (clouds above the service's 64-point minimum), so the
fuzzer starts inside the format and reaches the pre-processing. Python's
standard library only; the protobuf messages are encoded by hand (wire types 0 and 2, packed
repeated fields). Run from anywhere: python3 fuzz/seeds.py [ARANET_BINARY] — with the binary, the
REST body's LAS, LAZ and E57 seeds are written too, by `aranet convert` of the XYZ seed."""

import json
import math
import os
import struct
import subprocess
import sys
import tempfile

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "seeds")


def cloud(n, shift=0.0):
    """n points on a small helix."""
    return [[math.cos(i * 0.4) + shift, math.sin(i * 0.4), i * 0.05] for i in range(n)]


def f32le(points):
    return b"".join(struct.pack("<3f", *p) for p in points)


def varint(v):
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def field(number, value):
    """One field: int -> varint, bytes/str -> length-delimited."""
    if isinstance(value, bool) or isinstance(value, int):
        return varint(number << 3) + varint(int(value))
    if isinstance(value, str):
        value = value.encode()
    return varint(number << 3 | 2) + varint(len(value)) + value


def write(target, name, data):
    d = os.path.join(ROOT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def rest_body():
    # First byte picks the media type (crates/serve/src/fuzzing.rs: JSON, JSON; charset, PLY,
    # PCD, XYZ text, CSV, raw f32, LAS, LAZ, E57).
    pts = cloud(80)
    write("rest_body", "json", b"\x00" + json.dumps({"points": pts}).encode())
    write("rest_body", "json-options", b"\x01" + json.dumps({
        "points": pts, "reference": cloud(90),
        "options": {"timeout_ms": 500, "sampling": "random", "seed": 3, "surface_k": 1.5}}).encode())
    ply = "ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\nend_header\n" % len(pts)
    ply += "".join("%f %f %f\n" % tuple(p) for p in pts)
    write("rest_body", "ply", b"\x02" + ply.encode())
    head = "ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\nend_header\n" % len(pts)
    write("rest_body", "ply-binary", b"\x02" + head.encode() + f32le(pts))
    pcd = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH %d\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n" % (len(pts), len(pts))
    pcd += "".join("%f %f %f\n" % tuple(p) for p in pts)
    write("rest_body", "pcd", b"\x03" + pcd.encode())
    write("rest_body", "xyz", b"\x04" + "".join("%f %f %f\n" % tuple(p) for p in pts).encode())
    write("rest_body", "csv", b"\x05" + ("x,y,z\n" + "".join("%f,%f,%f\n" % tuple(p) for p in pts)).encode())
    write("rest_body", "raw", b"\x06" + f32le(pts))
    if len(sys.argv) > 1:
        with tempfile.TemporaryDirectory() as tmp:
            xyz = os.path.join(tmp, "seed.xyz")
            with open(xyz, "w") as f:
                f.write("".join("%f %f %f\n" % tuple(p) for p in pts))
            for pick, ext in ((7, "las"), (8, "laz"), (9, "e57")):
                out = os.path.join(tmp, "seed." + ext)
                subprocess.run([sys.argv[1], "convert", xyz, out], check=True)
                with open(out, "rb") as f:
                    write("rest_body", ext, bytes([pick]) + f.read())


def oip_rest():
    # First byte 0: JSON only; otherwise it sets the header length (crates/serve/src/fuzzing.rs).
    pts = cloud(80)
    flat = [c for p in pts for c in p]
    body = {"id": "seed", "inputs": [{"name": "points", "shape": [1, len(pts), 3],
                                      "datatype": "FP32", "data": flat}],
            "outputs": [{"name": "completed"}], "parameters": {"timeout_ms": 500}}
    write("oip_rest", "json", b"\x00" + json.dumps(body).encode())
    raw = f32le(pts)
    head = json.dumps({"inputs": [{"name": "points", "shape": [len(pts), 3], "datatype": "FP32",
                                   "parameters": {"binary_data_size": len(raw)}}],
                       "parameters": {"sampling": "random", "binary_data_output": True}}).encode()
    # The target cuts at cut * (len(body) + 8) // 255: pad the header with JSON whitespace until
    # some byte lands exactly on its end.
    while True:
        body = head + raw
        cut = [c for c in range(1, 256) if c * (len(body) + 8) // 255 == len(head)]
        if cut:
            break
        head += b" "
    write("oip_rest", "binary", bytes([cut[0]]) + body)


def infer_parameter(value):
    if isinstance(value, str):
        return field(3, value)
    return field(2, value)


def oip_grpc():
    pts = cloud(80)
    raw = f32le(pts)
    shape = varint(3 << 3 | 2) + varint(len(varint(1) + varint(len(pts)) + varint(3))) + \
        varint(1) + varint(len(pts)) + varint(3)
    tensor = field(1, "points") + field(2, "FP32") + shape
    params = field(1, "sampling") + field(2, infer_parameter("random"))
    msg = field(1, "aranet-rail") + field(3, "seed") + field(4, params) + field(5, tensor) + field(7, raw)
    write("oip_grpc", "raw", msg)
    contents = varint(6 << 3 | 2) + varint(len(raw)) + raw  # packed fp32_contents
    typed = field(1, "points") + field(2, "FP32") + shape + field(5, contents)
    write("oip_grpc", "typed", field(1, "aranet-rail") + field(5, typed))


def grpc_stream():
    def chunk(scan_id, points, last, options=None, model="aranet-rail"):
        m = field(1, scan_id) + field(2, model) + field(3, points)
        if options is not None:
            m += field(5, options)
        if last:
            m += field(6, True)
        return varint(len(m)) + m
    a, b = f32le(cloud(80)), f32le(cloud(70, 2.0))
    options = field(1, 500) + field(2, "fps") + field(3, 7)
    stream = chunk("a", a[:480], False, options) + chunk("b", b[:240], False) + \
        chunk("a", a[480:], True) + chunk("b", b[240:], True) + chunk("c", a[:36], False)
    write("grpc_stream", "interleaved", stream)


if __name__ == "__main__":
    rest_body()
    oip_rest()
    oip_grpc()
    grpc_stream()
