#!/usr/bin/env python3
"""Completes one scan file over REST, with Python's standard library alone.

    complete_rest.py URL SCAN [--model NAME] [--reference FILE] [--out ANSWER.ply]

URL is the server's HTTP address (e.g. http://127.0.0.1:8080). SCAN is sent as it is, its media
type taken from its extension (PLY, PCD, XYZ, CSV, LAS/LAZ, E57, raw f32 triplets). The quality
block is read from the JSON answer; with --out the completed cloud is fetched again as PLY
(`Accept: application/x-ply`, a `source` property: 0 observed, 1 predicted). Prints one JSON
summary. A reference (the part's CAD model as points) is sent as JSON, so it must be raw f32.
"""

import argparse
import json
import pathlib
import struct
import sys
import urllib.error
import urllib.request

MEDIA_TYPES = {
    ".ply": "application/x-ply",
    ".pcd": "application/x-pcd",
    ".xyz": "text/plain",
    ".txt": "text/plain",
    ".csv": "text/csv",
    ".las": "application/vnd.las",
    ".laz": "application/vnd.laszip",
    ".e57": "application/vnd.e57",
    ".bin": "application/octet-stream",
    ".raw": "application/octet-stream",
    ".f32": "application/octet-stream",
}


def raw_points(path):
    """The f32le x, y, z triplets of a raw file as a list of [x, y, z]."""
    data = pathlib.Path(path).read_bytes()
    values = struct.unpack(f"<{len(data) // 4}f", data)
    return [list(values[i:i + 3]) for i in range(0, len(values), 3)]


def post(url, body, content_type, accept="application/json"):
    request = urllib.request.Request(
        url, data=body, method="POST",
        headers={"content-type": content_type, "accept": accept})
    try:
        with urllib.request.urlopen(request, timeout=60) as response:
            return response.read()
    except urllib.error.HTTPError as e:
        # Every error answer is {"error": {"code", "message"}} (docs/api.md, "Errors").
        error = json.loads(e.read())["error"]
        sys.exit(f"{e.code} {error['code']}: {error['message']}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("url")
    ap.add_argument("scan", type=pathlib.Path)
    ap.add_argument("--model", help="a served model's name (default: the server's default)")
    ap.add_argument("--reference", type=pathlib.Path, help="raw f32 points of the whole part")
    ap.add_argument("--out", type=pathlib.Path, help="write the completed cloud here as PLY")
    a = ap.parse_args()

    route = f"/v1/models/{a.model}/complete" if a.model else "/v1/complete"
    if a.reference:
        body = json.dumps({"points": raw_points(a.scan),
                           "reference": raw_points(a.reference)}).encode()
        content_type = "application/json"
    else:
        body = a.scan.read_bytes()
        content_type = MEDIA_TYPES.get(a.scan.suffix.lower(), "application/octet-stream")
    answer = json.loads(post(a.url + route, body, content_type))
    q = answer["quality"]
    summary = {
        "model": answer["model"],
        "version": answer["version"],
        "points": len(answer["points"]),
        "predicted": len(answer["predicted"]),
        "expected_gt_to_pre": q["expected_gt_to_pre"],
        "failure_risk": q.get("failure_risk"),
        "familiarity": q.get("familiarity"),
        "reference": q["reference"],
        "total_ms": answer["timing_ms"]["total"],
    }
    if a.out:
        a.out.write_bytes(post(a.url + route, body, content_type, accept="application/x-ply"))
        summary["written"] = str(a.out)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
