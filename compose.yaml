# exorehab at a clinic: the dashboard server, PostgreSQL 15 and a TLS reverse proxy.
# Step by step: docs/deploy.md. Before the first `docker compose up -d`, make the two
# secret files (never commit them; `.dockerignore` and `.gitignore` keep them out):
#
#   mkdir -p deploy/secrets && chmod 700 deploy/secrets
#   python3 -c 'import secrets; print(secrets.token_urlsafe(48))' > deploy/secrets/token_key
#   python3 -c 'import secrets; print(secrets.token_urlsafe(32))' > deploy/secrets/db_password
#
# Only the proxy publishes ports; the app and the database are reachable on the
# compose network only. One app replica only: each would start its own robot loop.
name: exorehab

services:
  app:
    build:
      context: .
      dockerfile: Dockerfile
    image: exorehab:0.1.0
    restart: unless-stopped
    environment:
      EXOREHAB_ENV: production
      EXOREHAB_DATA_DIR: /data
      EXOREHAB_DATABASE_URL: postgresql+psycopg://exorehab@db:5432/exorehab
      EXOREHAB_DATABASE_PASSWORD_FILE: /run/secrets/db_password
      EXOREHAB_SECRET_KEY_FILE: /run/secrets/token_key
      EXOREHAB_TOKEN_MINUTES: "60"
      # /metrics answers an admin's token; a Prometheus scraper gets a token of its own:
      # make deploy/secrets/metrics_token (as token_key), then uncomment this line and the
      # two metrics_token lines below (deploy/prometheus.yml is the scrape job).
      # EXOREHAB_METRICS_TOKEN_FILE: /run/secrets/metrics_token
      # The control runtime's e-stop listener: the proxy routes /estop/* there, so the
      # dashboard posts STOP to a relative /estop/<id> on its own origin.
      EXOREHAB_ESTOP_HOST: 0.0.0.0
      EXOREHAB_ESTOP_PORT: "8001"
      EXOREHAB_ESTOP_PUBLIC_URL: /
      # The 3D view's own listener (another origin, so browsers render it in another
      # process): the proxy publishes it on port 8443 of the same site.
      EXOREHAB_VIEWER_PORT: "8002"
      EXOREHAB_VIEWER_PUBLIC_URL: https://${EXOREHAB_SITE:-localhost}:8443
      # The client address (sign-in throttling, the access log) is the proxy's
      # X-Forwarded-For, believed from the proxy's fixed address below only.
      EXOREHAB_TRUSTED_PROXIES: 172.30.42.10
    # The control loops ask for SCHED_FIFO (priority 40) and the control runtime for nice
    # -10, so that neither waits behind the web server on a busy host; these limits
    # allow that to the image's non-root user (no capability needed).
    ulimits:
      rtprio: 40
      nice: 30
    secrets:
      - token_key
      - db_password
      # - metrics_token
    volumes:
      - appdata:/data
    expose:
      - "8000"
      - "8001"
      - "8002"
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=4)"
      interval: 30s
      timeout: 5s
      retries: 3
      start_period: 60s

  db:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_DB: exorehab
      POSTGRES_USER: exorehab
      POSTGRES_PASSWORD_FILE: /run/secrets/db_password
    secrets:
      - db_password
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U exorehab -d exorehab"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s

  proxy:
    image: caddy:2
    restart: unless-stopped
    environment:
      # The name the clinic's browsers use for this server (see docs/deploy.md, TLS).
      EXOREHAB_SITE: ${EXOREHAB_SITE:-localhost}
      # "internal" (Caddy's own CA), or the paths of the clinic's certificate and key
      # as mounted below: "/certs/cert.pem /certs/key.pem".
      EXOREHAB_TLS: ${EXOREHAB_TLS:-internal}
    ports:
      - "443:443"
      - "8443:8443" # the 3D view's own origin (deploy/Caddyfile)
      - "80:80"
    networks:
      default:
        ipv4_address: 172.30.42.10 # = the app's EXOREHAB_TRUSTED_PROXIES
    volumes:
      - ./deploy/Caddyfile:/etc/caddy/Caddyfile:ro
      - ./deploy/certs:/certs:ro
      - caddydata:/data
      - caddyconfig:/config
    depends_on:
      app:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:2019/config/"]
      interval: 30s
      timeout: 5s
      retries: 3

# A fixed subnet, so that the proxy has a fixed address the app can trust (change both
# if it collides with a network of the clinic's).
networks:
  default:
    ipam:
      config:
        - subnet: 172.30.42.0/24

secrets:
  token_key:
    file: ./deploy/secrets/token_key
  db_password:
    file: ./deploy/secrets/db_password
  # metrics_token:
  #   file: ./deploy/secrets/metrics_token

volumes:
  appdata:
  pgdata:
  caddydata:
  caddyconfig:
