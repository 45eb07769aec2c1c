"""Consistency checks of deploy/ that no schema validator makes (run by .ci/validate-deploy).

  check.py k8s RENDERED.yaml         the rendered kustomize output of one overlay
  check.py compose                   compose.yaml's build context and bind-mount sources exist
  check.py dashboard-rules OUT.yml   every dashboard query as a recording rule, for promtool
  check.py metric-names              every aranet_* name used in deploy/ is one the service exports (docs/operations.md)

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
}
LIVENESS, READINESS = "/healthz", "/readyz"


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
            config = tomllib.loads(cm["data"]["aranet.toml"])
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
    spec = yaml.safe_load((COMPOSE / "compose.yaml").read_text())
    problems = []
    for name, svc in spec["services"].items():
        build = svc.get("build")
        if build:
            ctx = (COMPOSE / build["context"]).resolve()
            if not (ctx / build.get("dockerfile", "Dockerfile")).is_file():
                problems.append(f"{name}: no Dockerfile in build context {ctx}")
        for vol in svc.get("volumes", []):
            src = vol.split(":")[0]
            if src.startswith(".") and not (COMPOSE / src).exists():
                problems.append(f"{name}: bind mount source {src} does not exist")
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


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    fail({"k8s": lambda: check_k8s(*args), "compose": check_compose,
          "dashboard-rules": lambda: write_dashboard_rules(*args),
          "metric-names": check_metric_names}[cmd]())
