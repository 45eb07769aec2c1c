"""Drives aranet's Open Inference Protocol endpoints with the stock tritonclient, over HTTP
(JSON tensors and the binary tensor extension) and gRPC. Usage:

    oip_client.py HTTP_HOST:PORT GRPC_HOST:PORT SCAN.f32 OUT_DIR

SCAN.f32 holds the scan as f32le x, y, z triplets. Writes OUT_DIR/<case>.f32 (the `predicted`
output of each case) and prints one JSON object with what each call answered.
"""

import json
import os
import sys

import numpy as np
import tritonclient.grpc as grpcclient
import tritonclient.http as httpclient
from tritonclient.utils import InferenceServerException


def expect_error(call):
    try:
        call()
    except InferenceServerException as e:
        return str(e)
    raise AssertionError("the call should have failed")


def run(module, url, scan, out_dir, tag):
    client = module.InferenceServerClient(url=url)
    report = {
        "live": client.is_server_live(),
        "ready": client.is_server_ready(),
        "model_ready": client.is_model_ready("rail"),
        "absent_ready": client.is_model_ready("absent"),
    }
    meta = client.get_server_metadata()
    model = client.get_model_metadata("rail")
    if module is grpcclient:
        from google.protobuf.json_format import MessageToDict

        meta = MessageToDict(meta, preserving_proto_field_name=True)
        model = MessageToDict(model, preserving_proto_field_name=True)
    # Triton's model configuration, in tritonclient's own message on gRPC.
    config = client.get_model_config("rail")
    if module is grpcclient:
        config = MessageToDict(config.config, preserving_proto_field_name=True)
    report["config"] = {
        "max_batch_size": config.get("max_batch_size", 0),
        "inputs": [(t["name"], t["data_type"]) for t in config["input"]],
        "instances": config["instance_group"][0]["count"],
        "max_batch": config["parameters"]["aranet_max_batch"]["string_value"],
    }
    report["server_name"] = meta["name"]
    report["inputs"] = [t["name"] for t in model["inputs"]]
    report["outputs"] = [t["name"] for t in model["outputs"]]

    cases = {"binary": True}
    if module is httpclient:
        cases["json"] = False
    for case, binary in cases.items():
        inp = module.InferInput("points", list(scan.shape), "FP32")
        if module is httpclient:
            inp.set_data_from_numpy(scan, binary_data=binary)
            outputs = [
                module.InferRequestedOutput(name, binary_data=binary)
                for name in ("completed", "source", "predicted", "report")
            ]
        else:
            inp.set_data_from_numpy(scan)
            outputs = None
        result = client.infer("rail", [inp], outputs=outputs, request_id=f"{tag}-{case}")
        completed = result.as_numpy("completed")
        source = result.as_numpy("source")
        predicted = result.as_numpy("predicted")
        quality = json.loads(result.as_numpy("report")[0])
        predicted.astype("<f4").tofile(os.path.join(out_dir, f"{tag}-{case}.f32"))
        report[case] = {
            "completed_shape": list(completed.shape),
            "source_predicted": int((source == 1).sum()),
            "predicted_shape": list(predicted.shape),
            "basis": quality["quality"]["basis"],
            "batch_size": quality["batch_size"],
            "id": result.get_response()["id"] if module is httpclient else result.get_response().id,
        }
    # Triton's statistics: the completions above were counted (gRPC: tritonclient's message).
    stats = client.get_inference_statistics("rail")
    if module is grpcclient:
        stats = MessageToDict(stats, preserving_proto_field_name=True)
    rail = stats["model_stats"][0]
    report["stats"] = {
        "inference_count": int(rail.get("inference_count", 0)),
        "success": int(rail["inference_stats"]["success"].get("count", 0)),
    }
    # The surface filter as a request parameter.
    inp = module.InferInput("points", list(scan.shape), "FP32")
    inp.set_data_from_numpy(scan)
    result = client.infer("rail", [inp], parameters={"surface_k": 20.0})
    predicted = result.as_numpy("predicted")
    predicted.astype("<f4").tofile(os.path.join(out_dir, f"{tag}-filtered.f32"))
    report["filtered"] = {
        "predicted_shape": list(predicted.shape),
        "surface": json.loads(result.as_numpy("report")[0])["quality"]["surface"],
    }
    bad = module.InferInput("points", [1, 3], "FP32")
    bad.set_data_from_numpy(np.zeros((1, 3), dtype=np.float32))
    report["too_few_error"] = expect_error(lambda: client.infer("rail", [bad]))
    report["unknown_model_error"] = expect_error(lambda: client.infer("absent", [bad]))
    return report


def main():
    http_url, grpc_url, scan_path, out_dir = sys.argv[1:5]
    scan = np.fromfile(scan_path, dtype="<f4").reshape(-1, 3)
    print(json.dumps({
        "http": run(httpclient, http_url, scan, out_dir, "http"),
        "grpc": run(grpcclient, grpc_url, scan, out_dir, "grpc"),
    }))


if __name__ == "__main__":
    main()
