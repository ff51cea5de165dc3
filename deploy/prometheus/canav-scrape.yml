# Prometheus scrape configuration for canav (merge into prometheus.yml under scrape_configs).
# canav binds 127.0.0.1:9898 by default; for a remote Prometheus set [metrics] bind in
# canav.toml to the vehicle's network address (and firewall it), or scrape through a
# local agent / node-exporter textfile proxy.
scrape_configs:
  - job_name: canav
    scrape_interval: 5s
    scrape_timeout: 2s
    metrics_path: /metrics
    static_configs:
      - targets: ["127.0.0.1:9898"]
        labels:
          vehicle: "test-car-01"
