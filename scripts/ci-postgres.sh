#!/usr/bin/env bash
# PostgreSQL 15 from Debian's packages, for the API tests (see ci-recipes.md).
#
#   export EXOREHAB_TEST_PG_URL="$(bash scripts/ci-postgres.sh start)"
#   ...run the tests...
#   bash scripts/ci-postgres.sh stop
#
# start: installs postgresql if missing, creates and starts cluster 15/main if needed,
#        creates role `exo` (password `exo`) and database `exorehab_test` if missing,
#        waits until it accepts connections, and prints the URL (the only stdout line).
# stop:  stops the cluster only if `start` is the one that started it.
# url:   prints the URL.
# Every step is idempotent: a machine that already has the role, the database or a
# running server is fine. Needs root (apt-get, and acting as the postgres user).
set -euo pipefail

PG_VERSION=15
PG_CLUSTER=main
PG_PORT=5432
PG_ROLE=exo
PG_PASSWORD=exo
PG_DB=exorehab_test
URL="postgresql+psycopg://${PG_ROLE}:${PG_PASSWORD}@127.0.0.1:${PG_PORT}/${PG_DB}"
MARKER="${TMPDIR:-/tmp}/exorehab-ci-postgres.started"

log() { echo "ci-postgres: $*" >&2; }

as_postgres() {
  if [ "$(id -u)" -eq 0 ]; then
    runuser -u postgres -- "$@"
  else
    sudo -n -u postgres -- "$@"
  fi
}

cluster_status() {  # online | down | absent
  local line
  line=$(pg_lsclusters -h 2>/dev/null | awk -v v="$PG_VERSION" -v c="$PG_CLUSTER" '$1==v && $2==c')
  if [ -z "$line" ]; then echo absent; else echo "$line" | awk '{print $4}'; fi
}

psql_q() { as_postgres psql -p "$PG_PORT" -qtAc "$1"; }

start() {
  if [ ! -x "/usr/lib/postgresql/${PG_VERSION}/bin/postgres" ] || ! command -v pg_ctlcluster >/dev/null; then
    log "installing postgresql-${PG_VERSION} from Debian"
    apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "postgresql-${PG_VERSION}" >&2
  fi
  case "$(cluster_status)" in
    absent)
      log "creating cluster ${PG_VERSION}/${PG_CLUSTER}"
      pg_createcluster "$PG_VERSION" "$PG_CLUSTER" --port "$PG_PORT" >&2
      ;;
  esac
  if [ "$(cluster_status)" != online ]; then
    log "starting cluster ${PG_VERSION}/${PG_CLUSTER}"
    pg_ctlcluster "$PG_VERSION" "$PG_CLUSTER" start >&2
    touch "$MARKER"
  fi
  local i
  for i in $(seq 1 60); do  # at most 30 s
    if pg_isready -q -h 127.0.0.1 -p "$PG_PORT"; then break; fi
    if [ "$i" -eq 60 ]; then log "PostgreSQL did not become ready in 30 s"; exit 1; fi
    sleep 0.5
  done
  if [ "$(psql_q "SELECT 1 FROM pg_roles WHERE rolname = '${PG_ROLE}'")" != 1 ]; then
    log "creating role ${PG_ROLE}"
    psql_q "CREATE ROLE ${PG_ROLE} LOGIN PASSWORD '${PG_PASSWORD}'" >&2
  else
    psql_q "ALTER ROLE ${PG_ROLE} LOGIN PASSWORD '${PG_PASSWORD}'" >&2
  fi
  if [ "$(psql_q "SELECT 1 FROM pg_database WHERE datname = '${PG_DB}'")" != 1 ]; then
    log "creating database ${PG_DB}"
    as_postgres createdb -p "$PG_PORT" -O "$PG_ROLE" "$PG_DB" >&2
  fi
  echo "$URL"
}

stop() {
  if [ -f "$MARKER" ]; then
    if [ "$(cluster_status)" = online ]; then
      log "stopping cluster ${PG_VERSION}/${PG_CLUSTER}"
      pg_ctlcluster "$PG_VERSION" "$PG_CLUSTER" stop >&2
    fi
    rm -f "$MARKER"
  else
    log "cluster ${PG_VERSION}/${PG_CLUSTER} was not started by this script: left as it is"
  fi
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  url) echo "$URL" ;;
  *) echo "usage: $0 start|stop|url" >&2; exit 2 ;;
esac
