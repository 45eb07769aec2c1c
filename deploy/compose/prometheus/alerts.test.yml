# promtool unit tests of alerts.yml: each alert fires on a series shaped like its incident and
# stays silent on a healthy one.
rule_files:
  - alerts.yml
evaluation_interval: 1m

tests:
  - name: error rate over 5 % pages, a healthy mix does not
    interval: 1m
    input_series:
      # bad: 10 req/s of which 2/s are 503 and 1/s are 429 -> 30 %.
      - series: 'aranet_requests_total{job="aranet",instance="a:8080",model="aranet-rail",protocol="rest",code="200"}'
        values: '0+420x20'
      - series: 'aranet_requests_total{job="aranet",instance="a:8080",model="aranet-rail",protocol="rest",code="503"}'
        values: '0+120x20'
      - series: 'aranet_requests_total{job="aranet",instance="a:8080",model="aranet-rail",protocol="grpc",code="RESOURCE_EXHAUSTED"}'
        values: '0+60x20'
      # good: 400 req/min, 2 bad requests (400 is the client's fault and does not count).
      - series: 'aranet_requests_total{job="aranet",instance="b:8080",model="good",protocol="rest",code="200"}'
        values: '0+400x20'
      - series: 'aranet_requests_total{job="aranet",instance="b:8080",model="good",protocol="rest",code="400"}'
        values: '0+50x20'
    alert_rule_test:
      - eval_time: 4m
        alertname: AranetHighErrorRate
        exp_alerts: []
      - eval_time: 15m
        alertname: AranetHighErrorRate
        exp_alerts:
          - exp_labels:
              severity: page
              job: aranet
              model: aranet-rail
            exp_annotations:
              summary: "aranet aranet-rail: 30% of requests fail"
              runbook: docs/operations.md#alerts

  - name: p99 over 250 ms for 10 minutes
    interval: 1m
    input_series:
      # slow: every request lands in the 0.5 s bucket.
      - series: 'aranet_request_duration_seconds_bucket{job="aranet",model="slow",le="0.1"}'
        values: '0+0x30'
      - series: 'aranet_request_duration_seconds_bucket{job="aranet",model="slow",le="0.5"}'
        values: '0+60x30'
      - series: 'aranet_request_duration_seconds_bucket{job="aranet",model="slow",le="+Inf"}'
        values: '0+60x30'
      # fast: everything under 100 ms.
      - series: 'aranet_request_duration_seconds_bucket{job="aranet",model="fast",le="0.1"}'
        values: '0+60x30'
      - series: 'aranet_request_duration_seconds_bucket{job="aranet",model="fast",le="0.5"}'
        values: '0+60x30'
      - series: 'aranet_request_duration_seconds_bucket{job="aranet",model="fast",le="+Inf"}'
        values: '0+60x30'
    alert_rule_test:
      - eval_time: 8m
        alertname: AranetLatencyP99OverBudget
        exp_alerts: []
      - eval_time: 20m
        alertname: AranetLatencyP99OverBudget
        exp_alerts:
          - exp_labels:
              severity: ticket
              job: aranet
              model: slow
            exp_annotations:
              summary: "aranet slow: p99 latency 496ms over the 250 ms budget"
              runbook: docs/operations.md#alerts

  - name: queue above 75 % of max_queue
    interval: 1m
    input_series:
      - series: 'aranet_queue_depth{job="aranet",instance="a:8080",model="aranet-rail"}'
        values: '0 10 60x15'
      - series: 'aranet_queue_depth{job="aranet",instance="b:8080",model="aranet-rail"}'
        values: '4x17'
      - series: 'aranet_queue_capacity{job="aranet",instance="a:8080",model="aranet-rail"}'
        values: '64x17'
      - series: 'aranet_queue_capacity{job="aranet",instance="b:8080",model="aranet-rail"}'
        values: '64x17'
    alert_rule_test:
      - eval_time: 4m
        alertname: AranetQueueSaturated
        exp_alerts: []
      - eval_time: 12m
        alertname: AranetQueueSaturated
        exp_alerts:
          - exp_labels:
              severity: page
              job: aranet
              instance: a:8080
              model: aranet-rail
            exp_annotations:
              summary: "aranet a:8080: queue 60 deep, near max_queue"
              runbook: docs/operations.md#alerts

  - name: down or serving no model
    interval: 1m
    input_series:
      - series: 'up{job="aranet",instance="down:8080"}'
        values: '1 1 0x10'
      - series: 'up{job="aranet",instance="empty:8080"}'
        values: '1x12'
      - series: 'up{job="aranet",instance="ok:8080"}'
        values: '1x12'
      - series: 'aranet_model_info{job="aranet",instance="ok:8080",model="aranet-rail",version="1"}'
        values: '1x12'
    alert_rule_test:
      - eval_time: 1m
        alertname: AranetNotReady
        exp_alerts: []
      - eval_time: 6m
        alertname: AranetNotReady
        exp_alerts:
          - exp_labels:
              severity: page
              job: aranet
              instance: down:8080
            exp_annotations:
              summary: "aranet down:8080 is not ready"
              runbook: docs/operations.md#alerts
          - exp_labels:
              severity: page
              job: aranet
              instance: empty:8080
            exp_annotations:
              summary: "aranet empty:8080 is not ready"
              runbook: docs/operations.md#alerts

  - name: memory budget full
    interval: 1m
    input_series:
      - series: 'aranet_memory_refusals_total{job="aranet",instance="a:8080",protocol="rest",reason="full"}'
        values: '0+60x20'
      - series: 'aranet_memory_refusals_total{job="aranet",instance="b:8080",protocol="rest",reason="full"}'
        values: '0+1x20'
    alert_rule_test:
      - eval_time: 5m
        alertname: AranetMemoryBudgetFull
        exp_alerts: []
      - eval_time: 18m
        alertname: AranetMemoryBudgetFull
        exp_alerts:
          - exp_labels:
              severity: ticket
              job: aranet
              instance: a:8080
            exp_annotations:
              summary: "aranet a:8080: 1 requests/s refused for memory"
              runbook: docs/operations.md#alerts
