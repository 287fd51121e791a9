# Example Prometheus alerting rules for servodrift (`rule_files:` in
# prometheus.yml; scrape GET /metrics, with the read token as bearer token
# when one is configured). Checked by `promtool check rules` in
# tests/server/api/metrics_promtool_test.cc. Thresholds are examples: tune
# `for:` and the rates to the lab.
groups:
  - name: servodrift
    rules:
      - alert: ServodriftRunStalled
        # The server's own rule (stall_factor x the run's expected interval,
        # at least stall_min_s): an open run whose feeder stopped sending.
        expr: servodrift_run_stalled == 1
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "Run {{ $labels.run }} ({{ $labels.gyro }} on {{ $labels.table }}) is stalled"
          description: >-
            No sample committed for longer than the stall threshold
            (servodrift_run_last_sample_age_seconds says how long).
            Check the feeder of table {{ $labels.table }}.

      - alert: ServodriftStorageDegraded
        expr: servodrift_storage_degraded == 1
        for: 30s
        labels:
          severity: critical
        annotations:
          summary: "servodrift storage is failing on {{ $labels.instance }}"
          description: >-
            Writes are refused or retried and nothing is acknowledged
            (see /readyz and servodrift_storage_errors_total by kind).

      - alert: ServodriftFitFailures
        expr: increase(servodrift_fits_failed_total[1h]) + increase(servodrift_scheduled_fits_failed_total[1h]) > 0
        labels:
          severity: warning
        annotations:
          summary: "servodrift fits failed in the last hour on {{ $labels.instance }}"
          description: "Look at the failed window results of the runs (GET /api/v1/runs/{id}/fits)."

      - alert: ServodriftHighRejectionRate
        # More than 1 % of the lines received were rejected over 10 minutes.
        expr: >-
          sum by (instance) (rate(servodrift_samples_rejected_total[10m]))
          > 0.01 * (sum by (instance) (rate(servodrift_samples_accepted_total[10m]))
                    + sum by (instance) (rate(servodrift_samples_rejected_total[10m])))
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "servodrift rejects more than 1 % of the samples on {{ $labels.instance }}"
          description: "servodrift_samples_rejected_total by reason (parse, invalid, conflict) tells why."

      - alert: ServodriftAuthFailures
        expr: sum by (instance) (rate(servodrift_auth_failures_total[5m])) > 0.1
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "Repeated failed authentications on {{ $labels.instance }}"
