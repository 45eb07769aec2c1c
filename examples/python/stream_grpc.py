#!/usr/bin/env python3
"""Streams scans to `aranet.v1.CompletionService/CompleteStream` over gRPC, the way a scanner
gateway does: one long-lived stream, each scan sent in chunks, results back as they finish.

    stream_grpc.py HOST:PORT SCAN.bin [SCAN.bin ...] [--model NAME] [--chunk POINTS]

Each SCAN.bin holds f32le x, y, z triplets and goes out as scan `scan_id` = its file name, in
chunks of --chunk points (the last one with `last = true`). Prints one JSON line per result, in
completion order: the completion's model, version and predicted points, or the scan's error
(the stream stays open after one).

The message classes come from `proto/aranet.binpb`, the descriptor set of the repository's
protos (kept equal to the server's by its tests), so only `grpcio` and `protobuf` are needed;
stubs generated with `grpcio-tools` from `proto/aranet/v1/completion.proto` work the same.
"""

import argparse
import json
import pathlib

import grpc
from google.protobuf import descriptor_pb2, message_factory

DESCRIPTORS = pathlib.Path(__file__).resolve().parents[2] / "proto" / "aranet.binpb"
METHOD = "/aranet.v1.CompletionService/CompleteStream"


def message_classes(path):
    """The message classes of a descriptor set, by full name."""
    files = descriptor_pb2.FileDescriptorSet.FromString(path.read_bytes()).file
    return message_factory.GetMessages(files)


def chunks(scans, classes, model, chunk_points):
    """The stream's requests: every scan in chunks of `chunk_points` points."""
    ScanChunk = classes["aranet.v1.ScanChunk"]
    step = chunk_points * 12
    for path in scans:
        data = path.read_bytes()
        pieces = [data[i:i + step] for i in range(0, len(data), step)] or [b""]
        for i, piece in enumerate(pieces):
            yield ScanChunk(scan_id=path.name, model=model if i == 0 else "", points=piece,
                            last=i == len(pieces) - 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target")
    ap.add_argument("scans", nargs="+", type=pathlib.Path)
    ap.add_argument("--model", default="", help="a served model (default: the server's default)")
    ap.add_argument("--chunk", type=int, default=1000, help="points per chunk")
    a = ap.parse_args()

    classes = message_classes(DESCRIPTORS)
    with grpc.insecure_channel(a.target) as channel:
        stream = channel.stream_stream(
            METHOD,
            request_serializer=lambda m: m.SerializeToString(),
            response_deserializer=classes["aranet.v1.StreamResult"].FromString,
        )
        for result in stream(chunks(a.scans, classes, a.model, a.chunk), timeout=120):
            if result.WhichOneof("outcome") == "completion":
                c = result.completion
                line = {"scan_id": result.scan_id, "model": c.model, "version": c.version,
                        "predicted": len(c.predicted) // 12,
                        "expected_gt_to_pre": c.quality.expected_gt_to_pre.value}
            else:
                e = result.error
                line = {"scan_id": result.scan_id, "error": e.error_code, "message": e.message}
            print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
