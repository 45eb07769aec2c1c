#!/usr/bin/env python3
"""Completes one scan over the Open Inference Protocol (KServe v2 / Triton) with tritonclient.

    complete_oip.py HOST:PORT SCAN.bin [--model NAME] [--grpc]

HOST:PORT is the server's HTTP address (or, with --grpc, its gRPC address). SCAN.bin holds the
scan as f32le x, y, z triplets; it goes out as the `points` input, FP32 [N, 3]. The answer's
`completed` output holds the scan and then the predicted points, `source` marks them observed
(0) or predicted (1), `predicted` the predicted points alone, and `report` (one JSON string) the
quality block, timings and sampling. Prints one JSON summary.
"""

import argparse
import json

import numpy as np
import tritonclient.grpc as grpcclient
import tritonclient.http as httpclient


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("url")
    ap.add_argument("scan")
    ap.add_argument("--model", default="aranet-rail")
    ap.add_argument("--grpc", action="store_true", help="OIP over gRPC instead of HTTP")
    a = ap.parse_args()

    module = grpcclient if a.grpc else httpclient
    client = module.InferenceServerClient(url=a.url)
    points = np.fromfile(a.scan, dtype="<f4").reshape(-1, 3)
    tensor = module.InferInput("points", list(points.shape), "FP32")
    tensor.set_data_from_numpy(points)
    outputs = [module.InferRequestedOutput(name)
               for name in ("completed", "source", "predicted", "report")]
    result = client.infer(a.model, [tensor], outputs=outputs)
    completed = result.as_numpy("completed")
    source = result.as_numpy("source")
    # `report`: one JSON string with the answer's quality block, timings and sampling.
    report = json.loads(result.as_numpy("report")[0])
    quality = report["quality"]
    print(json.dumps({
        "model": a.model,
        "ready": client.is_model_ready(a.model),
        "completed": int(completed.shape[0]),
        "predicted": int((source == 1).sum()),
        "expected_gt_to_pre": quality["expected_gt_to_pre"],
        "failure_risk": quality.get("failure_risk"),
    }))


if __name__ == "__main__":
    main()
