"""Drives aranet's model-control calls with the stock tritonclient, over HTTP and gRPC:
get_model_repository_index, load_model and unload_model, with the admin key, with an
inference key and without a key. Prints one JSON object of what each call saw.

usage: repository_client.py HTTP_HOST:PORT GRPC_HOST:PORT ADMIN_KEY USER_KEY MODEL
"""

import json
import sys

import tritonclient.grpc as grpcclient
import tritonclient.http as httpclient
from tritonclient.utils import InferenceServerException

http_url, grpc_url, admin, user, model = sys.argv[1:6]
clients = {
    "http": httpclient.InferenceServerClient(url=http_url),
    "grpc": grpcclient.InferenceServerClient(url=grpc_url),
}


def bearer(key):
    return {"authorization": f"Bearer {key}"} if key else None


def index(client, key, protocol):
    if protocol == "grpc":
        got = client.get_model_repository_index(headers=bearer(key), as_json=True)
        return [
            {k: m.get(k, "") for k in ("name", "version", "state", "reason")}
            for m in got.get("models", [])
        ]
    got = client.get_model_repository_index(headers=bearer(key))
    return [{k: m.get(k, "") for k in ("name", "version", "state", "reason")} for m in got]


def refused(call):
    try:
        call()
    except InferenceServerException as e:
        return {"message": str(e.message()), "status": str(e.status())}
    return None


report = {}
for protocol, client in clients.items():
    seen = {"index_before": index(client, admin, protocol)}
    client.unload_model(model, headers=bearer(admin))
    seen["index_unloaded"] = index(client, admin, protocol)
    seen["ready_unloaded"] = client.is_model_ready(model, headers=bearer(user))
    client.load_model(model, headers=bearer(admin))
    seen["index_loaded"] = index(client, admin, protocol)
    seen["ready_loaded"] = client.is_model_ready(model, headers=bearer(user))
    seen["load_with_user_key"] = refused(lambda: client.load_model(model, headers=bearer(user)))
    seen["unload_without_key"] = refused(lambda: client.unload_model(model))
    seen["index_with_user_key"] = refused(lambda: index(client, user, protocol))
    seen["load_absent"] = refused(lambda: client.load_model("absent", headers=bearer(admin)))
    seen["load_with_config"] = refused(
        lambda: client.load_model(model, headers=bearer(admin), config="{}")
    )
    report[protocol] = seen
print(json.dumps(report))
