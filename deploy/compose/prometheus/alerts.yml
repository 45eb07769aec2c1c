# aranet alerts (docs/operations.md, "Alerts"). Unit-tested by alerts.test.yml
# (`promtool test rules alerts.test.yml`); what to do for each: docs/operations.md#alerts. Server-side failures are REST 5xx and 429 and the
# gRPC codes UNAVAILABLE, RESOURCE_EXHAUSTED, DEADLINE_EXCEEDED, INTERNAL, UNKNOWN.
groups:
  - name: aranet
    rules:
      - record: aranet:requests:rate5m
        expr: sum by (job, model) (rate(aranet_requests_total[5m]))
      - record: aranet:requests_failed:rate5m
        expr: >-
          sum by (job, model) (rate(aranet_requests_total{code=~"5..|429|UNAVAILABLE|RESOURCE_EXHAUSTED|DEADLINE_EXCEEDED|INTERNAL|UNKNOWN"}[5m]))
      - record: aranet:request_duration_seconds:p99_5m
        expr: >-
          histogram_quantile(0.99, sum by (job, model, le) (rate(aranet_request_duration_seconds_bucket[5m])))

      - alert: AranetHighErrorRate
        expr: >-
          aranet:requests_failed:rate5m / aranet:requests:rate5m > 0.05
          and aranet:requests:rate5m > 0.1
        for: 5m
        labels:
          severity: page
        annotations:
          summary: "aranet {{ $labels.model }}: {{ $value | humanizePercentage }} of requests fail"
          runbook: docs/operations.md#alerts

      - alert: AranetLatencyP99OverBudget
        expr: aranet:request_duration_seconds:p99_5m > 0.25
        for: 10m
        labels:
          severity: ticket
        annotations:
          summary: "aranet {{ $labels.model }}: p99 latency {{ $value | humanizeDuration }} over the 250 ms budget"
          runbook: docs/operations.md#alerts

      - alert: AranetQueueSaturated
        # 75 % of the model's own max_queue, which the service exports as aranet_queue_capacity.
        expr: >-
          max by (job, instance, model) (avg_over_time(aranet_queue_depth[2m]))
          > 0.75 * max by (job, instance, model) (aranet_queue_capacity)
        for: 5m
        labels:
          severity: page
        annotations:
          summary: "aranet {{ $labels.instance }}: queue {{ $value }} deep, near max_queue"
          runbook: docs/operations.md#alerts

      - alert: AranetNotReady
        # Down, or up but serving no model (aranet_model_info is exported per loaded model).
        expr: >-
          up{job="aranet"} == 0
          or (up{job="aranet"} == 1 unless on (job, instance) aranet_model_info)
        for: 2m
        labels:
          severity: page
        annotations:
          summary: "aranet {{ $labels.instance }} is not ready"
          runbook: docs/operations.md#alerts

      - alert: AranetMemoryBudgetFull
        # Requests refused because the memory budget stayed full for memory_wait_ms; these are
        # answered before the core sees them, so the error-rate alert does not count them.
        expr: >-
          sum by (job, instance) (rate(aranet_memory_refusals_total{reason="full"}[5m])) > 0.1
        for: 10m
        labels:
          severity: ticket
        annotations:
          summary: "aranet {{ $labels.instance }}: {{ $value | humanize }} requests/s refused for memory"
          runbook: docs/operations.md#alerts
