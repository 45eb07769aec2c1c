"""E57 written and read by pye57 (libE57Format) for crates/geometry/tests/it/io_thirdparty.rs.

  io_e57.py write OUT   writes two scan positions of a georeferenced part (poses ≈ 5·10⁶ m off
                        the origin, one rotated a quarter turn about z, a few points marked
                        invalid) with a WKT coordinate reference system; prints the points in
                        the file's common frame, as pye57 reads them back, as JSON
  io_e57.py read FILE   prints the coordinate metadata, the scan count, each scan's fields and
                        the points of every scan in the file's frame as JSON
"""

import json
import sys

import numpy as np
import pye57
from pye57 import libe57

WKT = 'PROJCS["ETRS89 / UTM zone 32N",GEOGCS["ETRS89"],UNIT["metre",1]]'


class WithCrs(pye57.E57):
    """pye57's writer with the root's coordinate metadata set (it writes an empty one)."""

    def write_default_header(self):
        imf = self.image_file
        imf.extensionsAdd("", libe57.E57_V1_0_URI)
        self.root.set("formatName", libe57.StringNode(imf, "ASTM E57 3D Imaging Data File"))
        self.root.set("guid", libe57.StringNode(imf, "{6d3b3c1e-0a4f-4b8e-9d1c-3f1e2a5b7c90}"))
        self.root.set("versionMajor", libe57.IntegerNode(imf, libe57.E57_FORMAT_MAJOR))
        self.root.set("versionMinor", libe57.IntegerNode(imf, libe57.E57_FORMAT_MINOR))
        self.root.set("coordinateMetadata", libe57.StringNode(imf, WKT))
        self.root.set("data3D", libe57.VectorNode(imf, True))
        self.root.set("images2D", libe57.VectorNode(imf, True))


def scan(n, phase):
    t = np.arange(n) * 0.02 + phase
    x = 3.0 * np.cos(t) + 0.0001 * np.arange(n)
    y = 2.0 * np.sin(t)
    z = 0.5 * t
    invalid = (np.arange(n) % 37 == 5).astype(np.int8)
    return {"cartesianX": x, "cartesianY": y, "cartesianZ": z, "cartesianInvalidState": invalid}


def global_points(e57):
    out = []
    for i in range(e57.scan_count):
        d = e57.read_scan(i, ignore_missing_fields=True)
        out.extend(np.stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]], axis=1).tolist())
    return out


def write(path):
    e57 = WithCrs(path, mode="w")
    quarter = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    e57.write_scan_raw(scan(300, 0.0), name="north", rotation=np.array([1.0, 0.0, 0.0, 0.0]),
                       translation=np.array([5_432_100.0, 612_345.0, 250.0]))
    e57.write_scan_raw(scan(200, 1.0), name="south", rotation=quarter,
                       translation=np.array([5_432_104.5, 612_341.25, 250.5]))
    e57.close()
    print(json.dumps({"points": global_points(pye57.E57(path))}))


def read(path):
    e57 = pye57.E57(path)
    root = e57.root
    metadata = root["coordinateMetadata"].value() if root.isDefined("coordinateMetadata") else None
    print(json.dumps({
        "coordinate_metadata": metadata,
        "scans": e57.scan_count,
        "fields": [list(e57.get_header(i).point_fields) for i in range(e57.scan_count)],
        "points": global_points(e57),
    }))


if __name__ == "__main__":
    if sys.argv[1] == "write":
        write(sys.argv[2])
    else:
        read(sys.argv[2])
