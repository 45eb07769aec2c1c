"""The command line, environment and probe/scrape paths KServe would give aranet's container
for deploy/kserve/inferenceservice.yaml on deploy/kserve/servingruntime.yaml, moved onto this
machine: `/mnt/models` (where KServe puts the storageUri's content) becomes REPOSITORY,
`{{.Name}}` the InferenceService's name, and every `0.0.0.0:PORT` listener 127.0.0.1:0.

  kserve_runtime.py REPOSITORY   prints {"args", "env", "model", "port", "readiness", "metrics"}
"""

import json
import sys
from pathlib import Path

import yaml

KSERVE = Path(__file__).resolve().parents[2] / "deploy" / "kserve"


def main(repository):
    runtime = yaml.safe_load((KSERVE / "servingruntime.yaml").read_text())
    service = yaml.safe_load((KSERVE / "inferenceservice.yaml").read_text())
    name = service["metadata"]["name"]
    (container,) = runtime["spec"]["containers"]

    def local(arg):
        arg = arg.replace("{{.Name}}", name).replace("/mnt/models", repository)
        return "127.0.0.1:0" if arg.startswith("0.0.0.0:") else arg

    annotations = runtime["metadata"]["annotations"]
    print(json.dumps({
        "args": [local(a) for a in container["args"]],
        "env": {e["name"]: e["value"] for e in container.get("env", [])},
        "model": name,
        "port": container["ports"][0]["containerPort"],
        "readiness": container["readinessProbe"]["httpGet"],
        "metrics": {"port": int(annotations["prometheus.kserve.io/port"]),
                    "path": annotations["prometheus.kserve.io/path"]},
    }))


if __name__ == "__main__":
    main(sys.argv[1])
