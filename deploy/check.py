"""Consistency checks of deploy/ that no schema validator makes (run by .ci/validate-deploy).

  check.py k8s RENDERED.yaml         the rendered kustomize output of one overlay
  check.py compose                   the compose files' build context and bind-mount sources exist, and
                                     Prometheus scrapes the ops port of the mounted aranet.toml
  check.py dashboard-rules OUT.yml   every dashboard query as a recording rule, for promtool
  check.py metric-names              every aranet_* name used in deploy/ is one the service exports (docs/operations.md)
  check.py kserve                    deploy/kserve/ loads into the kserve SDK's models, field by field, and the
                                     InferenceService fits its ServingRuntime (run in a venv with `kserve`)

Exits non-zero with one line per problem.
"""

import json
import re
import sys
import tomllib
from pathlib import Path

import yaml

DEPLOY = Path(__file__).resolve().parent
COMPOSE = DEPLOY / "compose"
KSERVE = DEPLOY / "kserve"
DASHBOARD = COMPOSE / "grafana" / "dashboards" / "aranet.json"
# The metrics of crates/serve/src/telemetry.rs (docs/operations.md); aranet_quality_* is a family of histograms.
METRICS = {
    "aranet_requests_total", "aranet_request_duration_seconds", "aranet_queue_duration_seconds",
    "aranet_inference_duration_seconds", "aranet_preprocess_duration_seconds",
    "aranet_postprocess_duration_seconds", "aranet_batch_size", "aranet_queue_depth",
    "aranet_inflight_requests", "aranet_points_total", "aranet_model_info",
    "aranet_queue_capacity", "aranet_ready", "aranet_connections_open",
    "aranet_connections_refused_total", "aranet_connection_closes_total",
    "aranet_memory_budget_bytes", "aranet_memory_reserved_bytes", "aranet_memory_refusals_total",
    "aranet_tls_reloads_total",
}
LIVENESS, READINESS = "/healthz", "/readyz"
DEFAULT_HTTP = "0.0.0.0:8080"


def effective_config(container, toml):
    """aranet.toml overlaid with the container's ARANET_* variables and `--key value` args."""
    config = dict(toml)
    for e in container.get("env", []):
        if e["name"].startswith("ARANET_") and "value" in e:
            config[e["name"][len("ARANET_"):].lower()] = e["value"]
    args = container.get("args", [])
    for flag, value in zip(args, args[1:]):
        if flag.startswith("--"):
            config[flag[2:].replace("-", "_")] = value
    return config


def port_of(addr):
    return int(str(addr).rsplit(":", 1)[1])


def probe_problems(where, port, config, scrape=False):
    """A probe on `port` must reach the ops listener, or the HTTP port while it is plain; a
    scrape must reach the ops listener when there is one (/metrics then leaves the HTTP port)."""
    ops = port_of(config["metrics"]) if "metrics" in config else None
    tls = "tls_cert" in config
    plain_http = port == port_of(config.get("http", DEFAULT_HTTP)) and not tls
    if port == ops or (plain_http and (ops is None or not scrape)):
        return []
    why = "the HTTP port speaks TLS" if tls else "/metrics is on the ops port" if plain_http else "no listener there"
    return [f"{where} on port {port}: not the plain ops port (metrics = {config.get('metrics')}); {why}"]


def fail(problems):
    for p in problems:
        print(f"deploy check: {p}", file=sys.stderr)
    sys.exit(1 if problems else 0)


def check_k8s(rendered):
    docs = [d for d in yaml.safe_load_all(Path(rendered).read_text()) if d]
    by_kind = {}
    for d in docs:
        by_kind.setdefault(d["kind"], []).append(d)
    problems = []
    services = by_kind.get("Service", [])
    for sm in by_kind.get("ServiceMonitor", []):
        want = sm["spec"]["selector"]["matchLabels"]
        hits = [s for s in services
                if all(s["metadata"].get("labels", {}).get(k) == v for k, v in want.items())]
        if len(hits) != 1:
            problems.append(f"ServiceMonitor {sm['metadata']['name']} selects {len(hits)} Services, want 1")
            continue
        ports = {p.get("name") for p in hits[0]["spec"]["ports"]}
        for ep in sm["spec"]["endpoints"]:
            if ep["port"] not in ports:
                problems.append(f"ServiceMonitor port {ep['port']!r} not on Service {hits[0]['metadata']['name']}")
    configs = {c["metadata"]["name"]: c for c in by_kind.get("ConfigMap", [])}
    for dep in by_kind.get("Deployment", []):
        spec = dep["spec"]["template"]["spec"]
        volumes = {v["name"]: v for v in spec.get("volumes", [])}
        for c in spec["containers"]:
            if c.get("livenessProbe", {}).get("httpGet", {}).get("path") != LIVENESS:
                problems.append(f"{c['name']}: liveness probe must GET {LIVENESS}")
            if c.get("readinessProbe", {}).get("httpGet", {}).get("path") != READINESS:
                problems.append(f"{c['name']}: readiness probe must GET {READINESS}")
            mounts = [m for m in c.get("volumeMounts", []) if "configMap" in volumes.get(m["name"], {})]
            if len(mounts) != 1:
                problems.append(f"{c['name']}: want one ConfigMap mount for aranet.toml")
                continue
            cm = configs.get(volumes[mounts[0]["name"]]["configMap"]["name"])
            if cm is None or "aranet.toml" not in cm.get("data", {}):
                problems.append(f"{c['name']}: mounted ConfigMap has no aranet.toml")
                continue
            config = effective_config(c, tomllib.loads(cm["data"]["aranet.toml"]))
            named = {p["name"]: p["containerPort"] for p in c.get("ports", []) if "name" in p}
            for kind in ("startupProbe", "livenessProbe", "readinessProbe"):
                port = c.get(kind, {}).get("httpGet", {}).get("port")
                if port is not None:
                    problems += probe_problems(f"{c['name']} {kind}", named.get(port, port), config)
            scrape = dep["spec"]["template"]["metadata"].get("annotations", {}).get("prometheus.io/port")
            if scrape is not None:
                problems += probe_problems("prometheus.io/port", int(scrape), config, scrape=True)
            for sm in by_kind.get("ServiceMonitor", []):
                for svc in services:
                    for sp in svc["spec"]["ports"]:
                        if sp.get("name") in {ep["port"] for ep in sm["spec"]["endpoints"]}:
                            target = sp.get("targetPort", sp["port"])
                            problems += probe_problems(f"ServiceMonitor {sm['metadata']['name']}",
                                                       named.get(target, target), config, scrape=True)
            pre = c.get("lifecycle", {}).get("preStop", {}).get("exec", {}).get("command", [])
            sleep = int(pre[1]) if pre[:1] == ["sleep"] else 0
            need = sleep + int(config["shutdown_grace_s"]) + 1
            have = spec.get("terminationGracePeriodSeconds", 30)
            if have < need:
                problems.append(f"terminationGracePeriodSeconds {have} < preStop {sleep} + shutdown_grace_s "
                                f"{config['shutdown_grace_s']} + 1")
    for hpa in by_kind.get("HorizontalPodAutoscaler", []):
        names = {m["pods"]["metric"]["name"] for m in hpa["spec"]["metrics"] if m["type"] == "Pods"}
        if names != {"aranet_queue_depth"}:
            problems.append(f"HPA {hpa['metadata']['name']} scales on pods metrics {sorted(names)}")
    return problems


def check_compose():
    problems = []
    for path in sorted(COMPOSE.glob("compose*.yaml")):
        spec = yaml.safe_load(path.read_text())
        for name, svc in spec["services"].items():
            build = svc.get("build")
            if build:
                ctx = (COMPOSE / build["context"]).resolve()
                if not (ctx / build.get("dockerfile", "Dockerfile")).is_file():
                    problems.append(f"{path.name} {name}: no Dockerfile in build context {ctx}")
            for vol in svc.get("volumes", []):
                src = vol.split(":")[0]
                if src.startswith(".") and not (COMPOSE / src).exists():
                    problems.append(f"{path.name} {name}: bind mount source {src} does not exist")
    base = yaml.safe_load((COMPOSE / "compose.yaml").read_text())["services"]["aranet"]
    toml = next(v.split(":")[0] for v in base["volumes"] if v.split(":")[1].endswith("aranet.toml"))
    config = tomllib.loads((COMPOSE / toml).read_text())
    prometheus = yaml.safe_load((COMPOSE / "prometheus" / "prometheus.yml").read_text())
    for job in prometheus["scrape_configs"]:
        for target in (t for sc in job.get("static_configs", []) for t in sc["targets"]):
            if target.startswith("aranet:"):
                problems += probe_problems(f"Prometheus job {job['job_name']}", port_of(target),
                                           {**config, "tls_cert": "compose.tls.yaml"}, scrape=True)
    health = re.search(r"^ENV HEALTHCHECK_PORT=(\d+)", (DEPLOY.parent / "Dockerfile").read_text(), re.M)
    problems += probe_problems("Dockerfile HEALTHCHECK_PORT", int(health[1]) if health else 8080,
                               {**config, "tls_cert": "compose.tls.yaml"})
    return problems


def dashboard_exprs():
    dash = json.loads(DASHBOARD.read_text())
    panels = list(dash["panels"])
    for p in dash["panels"]:
        panels += p.get("panels", [])
    return [(p["title"], t["expr"]) for p in panels for t in p.get("targets", [])]


def write_dashboard_rules(out):
    """Grafana variables replaced by values of their kind, each query a recording rule."""
    subst = {"$__rate_interval": "5m", "${signal}": "aranet_quality_seam_gap", "$model": ".+"}
    rules = []
    for i, (title, expr) in enumerate(dashboard_exprs()):
        for k, v in subst.items():
            expr = expr.replace(k, v)
        if "$" in expr:
            return [f"panel {title!r}: unsubstituted variable in {expr}"]
        rules.append({"record": f"dashboard:query_{i}", "expr": expr})
    Path(out).write_text(yaml.safe_dump({"groups": [{"name": "dashboard", "rules": rules}]}))
    return []


def check_metric_names():
    files = [DASHBOARD, COMPOSE / "prometheus" / "alerts.yml", *sorted((DEPLOY / "k8s").rglob("*.yaml"))]
    problems = []
    for f in files:
        for name in sorted(set(re.findall(r"\baranet_[a-z0-9_]+", f.read_text()))):
            base = re.sub(r"_(bucket|sum|count)$", "", name)
            if base not in METRICS and not base.startswith("aranet_quality_"):
                problems.append(f"{f.relative_to(DEPLOY)}: {name} is not a metric the service exports")
    return problems


def sdk_model(data, type_name, where, problems):
    """`data` built into the kserve SDK's (or, for core types, the kubernetes client's) model
    `type_name`, the OpenAPI generator's classes; every key that is not a field of its model is
    a problem (the SDK's own deserializer drops those silently)."""
    import kserve
    import kubernetes.client

    if m := re.fullmatch(r"[lL]ist\[(.+)\]", type_name):
        return [sdk_model(v, m[1], f"{where}[{i}]", problems) for i, v in enumerate(data)]
    if m := re.fullmatch(r"(?:dict\(|Dict\[)[^,]+, (.+)[)\]]", type_name):
        return {k: sdk_model(v, m[1], f"{where}.{k}", problems) for k, v in data.items()}
    if type_name in {"str", "int", "bool", "float", "object", "datetime", "date"}:
        return data
    klass = getattr(kserve.models, type_name, None) or getattr(kubernetes.client, type_name)
    if not isinstance(data, dict):
        problems.append(f"{where}: a {type_name} expected, not {data!r}")
        return None
    fields = {key: attr for attr, key in klass.attribute_map.items()}
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            problems.append(f"{where}.{key}: not a field of {type_name}")
            continue
        kwargs[fields[key]] = sdk_model(value, klass.openapi_types[fields[key]], f"{where}.{key}", problems)
    try:
        return klass(**kwargs)
    except ValueError as e:
        problems.append(f"{where}: {e}")
        return None


def check_kserve():
    problems = []
    runtime_doc = yaml.safe_load((KSERVE / "servingruntime.yaml").read_text())
    service_doc = yaml.safe_load((KSERVE / "inferenceservice.yaml").read_text())
    runtime = sdk_model(runtime_doc, "V1alpha1ServingRuntime", "servingruntime.yaml", problems)
    service = sdk_model(service_doc, "V1beta1InferenceService", "inferenceservice.yaml", problems)
    if problems:
        return problems
    model = service.spec.predictor.model
    if model.runtime != runtime.metadata.name:
        problems.append(f"InferenceService runs on {model.runtime!r}, the runtime is {runtime.metadata.name!r}")
    formats = {(f.name, f.version) for f in runtime.spec.supported_model_formats}
    if (model.model_format.name, model.model_format.version) not in formats:
        problems.append(f"model format {model.model_format.name} {model.model_format.version} not in {formats}")
    if model.protocol_version not in runtime.spec.protocol_versions:
        problems.append(f"protocol {model.protocol_version} not one of {runtime.spec.protocol_versions}")
    (container,) = runtime.spec.containers
    if container.name != "kserve-container":
        problems.append(f"the runtime's container is {container.name!r}: KServe wants kserve-container")
    args = container.args
    flags = dict(zip(args[1:], args[2:]))
    if args[:1] != ["serve"] or flags.get("--models") != "/mnt/models":
        problems.append(f"the container must run `serve --models /mnt/models`: {args}")
    if flags.get("--default-model") != "{{.Name}}":
        problems.append("the default model must be the InferenceService's name ({{.Name}})")
    config = effective_config(runtime_doc["spec"]["containers"][0], {})
    (port,) = [p.container_port for p in container.ports]
    if port != port_of(config.get("http", DEFAULT_HTTP)) or "metrics" in config or "tls_cert" in config:
        problems.append(f"Knative routes one port: {port} must be the plain HTTP listener, no ops listener")
    probe = container.readiness_probe.http_get
    if (probe.path, probe.port) != (READINESS, port):
        problems.append(f"readiness probe GET {probe.path} on {probe.port}, want {READINESS} on {port}")
    annotations = runtime.metadata.annotations or {}
    scrape = (annotations.get("prometheus.kserve.io/port"), annotations.get("prometheus.kserve.io/path"))
    if scrape != (str(port), "/metrics"):
        problems.append(f"prometheus.kserve.io port/path {scrape}, want ({port}, /metrics)")
    return problems


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    fail({"k8s": lambda: check_k8s(*args), "compose": check_compose,
          "dashboard-rules": lambda: write_dashboard_rules(*args),
          "metric-names": check_metric_names, "kserve": check_kserve}[cmd]())
