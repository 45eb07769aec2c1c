"""LAS/LAZ written and read by laspy (with the lazrs backend) for crates/geometry/tests/it/io_thirdparty.rs.

  io_las.py write OUT VERSION   writes a georeferenced cloud (offsets ≈ 5·10⁶ m, scale 1e-4, a
                                WKT coordinate reference system VLR); LAZ when OUT ends in .laz
  io_las.py read FILE           prints the header fields, the VLRs and the points as JSON
"""

import json
import sys

import laspy
import numpy as np

WKT = 'PROJCS["ETRS89 / UTM zone 32N",GEOGCS["ETRS89"],UNIT["metre",1]]'


def cloud():
    t = np.arange(300) * 0.013
    x = 5_432_100.0 + 3.0 * np.cos(t) + 0.0001 * np.arange(300)
    y = 612_345.0 + 2.0 * np.sin(t)
    z = 250.0 + 0.5 * t
    return x, y, z


def write(path, version):
    header = laspy.LasHeader(point_format=0, version=version)
    header.offsets = np.array([5_432_000.0, 612_000.0, 0.0])
    header.scales = np.array([1e-4, 1e-4, 1e-4])
    header.vlrs.append(laspy.VLR(user_id="LASF_Projection", record_id=2112, description="OGC WKT", record_data=WKT.encode() + b"\0"))
    las = laspy.LasData(header)
    las.x, las.y, las.z = cloud()
    las.write(path)
    x, y, z = cloud()
    print(json.dumps({"points": np.stack([x, y, z], axis=1).tolist()}))


def vlr_bytes(vlr):
    """A VLR's record bytes (laspy parses the records it knows, e.g. WKT, into objects)."""
    return bytes(vlr.record_data) if hasattr(vlr, "record_data") else vlr.record_data_bytes()


def read(path):
    las = laspy.read(path)
    h = las.header
    print(json.dumps({
        "version": f"{h.version.major}.{h.version.minor}",
        "point_format": h.point_format.id,
        "count": int(h.point_count),
        "scales": [float(s) for s in h.scales],
        "offsets": [float(o) for o in h.offsets],
        "vlrs": [[v.user_id, v.record_id, vlr_bytes(v).decode("latin-1")] for v in h.vlrs
                 if v.user_id != "laszip encoded"],
        "points": np.stack([las.x, las.y, las.z], axis=1).tolist(),
    }))


if __name__ == "__main__":
    if sys.argv[1] == "write":
        write(sys.argv[2], sys.argv[3])
    else:
        read(sys.argv[2])
