"""Third-party PLY check with plyfile.

read PATH   -> JSON: vertex count, (name, dtype) of each vertex property, comments,
               the vertex rows as lists.
write PATH  -> writes a binary little-endian PLY with x, y, z (float32), intensity (float64),
               red (uint8) and a face element, from fixed values.
"""
import json
import sys

import numpy as np
from plyfile import PlyData, PlyElement


def read(path):
    ply = PlyData.read(path)
    v = ply["vertex"]
    props = [(p.name, v.data.dtype[p.name].name) for p in v.properties]
    rows = [[float(v.data[name][i]) for name, _ in props] for i in range(v.count)]
    print(json.dumps({"count": v.count, "properties": props, "comments": ply.comments,
                      "text": ply.text, "rows": rows}))


def write(path):
    n = 5
    vertex = np.zeros(n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"),
                                ("intensity", "f8"), ("red", "u1")])
    vertex["x"] = np.arange(n) * 0.5
    vertex["y"] = -np.arange(n, dtype=np.float32)
    vertex["z"] = 1.25
    vertex["intensity"] = np.arange(n) / 4.0
    vertex["red"] = np.arange(n) * 50
    face = np.array([([0, 1, 2],), ([2, 3, 4],)], dtype=[("vertex_indices", "i4", (3,))])
    PlyData([PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")],
            text=False, byte_order="<", comments=["written by plyfile"]).write(path)


if __name__ == "__main__":
    {"read": read, "write": write}[sys.argv[1]](sys.argv[2])
