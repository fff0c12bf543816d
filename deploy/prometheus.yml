# An example scrape job for the clinic's Prometheus (exorehab runs none itself).
#
# GET /metrics answers only a bearer token (app/server/metrics.py): the scrape token
# the app reads from EXOREHAB_METRICS_TOKEN_FILE (compose.yaml: uncomment the
# metrics_token lines), or an admin's login token. Make the token once, give the same
# file to the app (deploy/secrets/metrics_token) and to Prometheus:
#
#   python3 -c 'import secrets; print(secrets.token_urlsafe(48))' > deploy/secrets/metrics_token
#
# Prometheus reaches the app through the TLS proxy, like the browsers (only the proxy
# publishes ports). Without the token, or with a wrong one, /metrics answers 401.
scrape_configs:
  - job_name: exorehab
    scheme: https
    metrics_path: /metrics
    scrape_interval: 15s
    authorization:
      type: Bearer
      credentials_file: /etc/prometheus/secrets/metrics_token
    tls_config:
      # Caddy's internal CA (deploy/Caddyfile, EXOREHAB_TLS=internal), or the clinic's
      ca_file: /etc/prometheus/certs/root.crt
    static_configs:
      - targets: ["exorehab.clinic.lan:443"]
