#!/usr/bin/env bash
# make test-cluster: Postgres and Redis from Debian's packages on loopback, two Celery workers, and the cluster test
# (tests/cluster: two dates of the demo season built through them, compared with the local run). Everything lives
# in one temporary folder and is stopped on exit, pass or fail.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
BIN=$(dirname "$PY")
PG_BIN=${PG_BIN:-$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1)}
for need in "$PG_BIN/initdb" "$PG_BIN/pg_ctl" "$(command -v redis-server || true)"; do
  [ -x "$need" ] || { echo "test-cluster: $need is missing: install Debian's postgresql and redis-server" >&2; exit 1; }
done

ROOT=$(mktemp -d /tmp/farmmap-cluster-XXXXXX)
chmod 755 "$ROOT"
PG_PORT=${PG_PORT:-55439}
REDIS_PORT=${REDIS_PORT:-56389}
AS_PG=()
if [ "$(id -u)" = 0 ]; then AS_PG=(runuser -u postgres --); fi  # postgres refuses to run as root
WORKERS=()

stop() {
  for pid in "${WORKERS[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${WORKERS[@]}"; do wait "$pid" 2>/dev/null || true; done
  [ -f "$ROOT/redis.pid" ] && kill "$(cat "$ROOT/redis.pid")" 2>/dev/null || true
  [ -d "$ROOT/pg" ] && "${AS_PG[@]}" "$PG_BIN/pg_ctl" -D "$ROOT/pg" -m fast -w stop >/dev/null 2>&1 || true
  if [ "${KEEP_CLUSTER_ROOT:-0}" = 1 ]; then echo "test-cluster: left $ROOT"; else rm -rf "$ROOT"; fi
}
trap stop EXIT

echo "test-cluster: Postgres on 127.0.0.1:$PG_PORT, Redis on 127.0.0.1:$REDIS_PORT, in $ROOT"
mkdir "$ROOT/pg" "$ROOT/pgsock"
[ ${#AS_PG[@]} -gt 0 ] && chown postgres "$ROOT/pg" "$ROOT/pgsock"
"${AS_PG[@]}" "$PG_BIN/initdb" -D "$ROOT/pg" -U farmmap --auth=trust -E UTF8 >"$ROOT/initdb.log"
"${AS_PG[@]}" "$PG_BIN/pg_ctl" -D "$ROOT/pg" -l "$ROOT/pgsock/postgres.log" -w \
  -o "-c listen_addresses=127.0.0.1 -p $PG_PORT -k $ROOT/pgsock" start >/dev/null
"${AS_PG[@]}" "$PG_BIN/createdb" -h 127.0.0.1 -p "$PG_PORT" -U farmmap dagster
redis-server --bind 127.0.0.1 --port "$REDIS_PORT" --save "" --appendonly no --daemonize yes \
  --pidfile "$ROOT/redis.pid" --logfile "$ROOT/redis.log" --dir "$ROOT"

export FARMMAP_PROFILE=cluster FARMMAP_CLUSTER=1 FARMMAP_CLUSTER_ROOT="$ROOT"
export FARMMAP_PG_URL=postgresql+psycopg2://farmmap@127.0.0.1:$PG_PORT/dagster
export FARMMAP_CELERY_BROKER=redis://127.0.0.1:$REDIS_PORT/0 FARMMAP_CELERY_BACKEND=redis://127.0.0.1:$REDIS_PORT/1
export DAGSTER_HOME="$ROOT/dagster" PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
# the folders and config every process shares (tests/cluster writes the surveys there)
export FARMMAP_SURVEYS="$ROOT/surveys" FARMMAP_WORK="$ROOT/work" FARMMAP_STORE="$ROOT/maps" \
  FARMMAP_PRESET=quick FARMMAP_CONFIG="$PWD/tests/cluster/cluster.yaml"
"$PY" -c "from pathlib import Path; from workflows.run import ensure_dagster_home; ensure_dagster_home(Path('$DAGSTER_HOME'))"
mkdir "$ROOT/celery"
"$PY" -c "from workflows.profiles import celery_config_module, load_profile; print(celery_config_module(load_profile()))" \
  >"$ROOT/celery/dagster_celery_config.py"

for name in worker-a worker-b; do  # one process each (--concurrency 1): the two workers share out the steps
  PYTHONPATH="$ROOT/celery:$PYTHONPATH" "$BIN/celery" -A dagster_celery.app worker -Q dagster -n "$name@%h" \
    --concurrency 1 --prefetch-multiplier 1 -l WARNING >"$ROOT/$name.log" 2>&1 &
  WORKERS+=($!)
done
"$PY" -m pytest -q -m cluster tests/cluster "$@"
