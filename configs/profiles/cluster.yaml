# The cluster profile: Postgres run/event/schedule storage (dagster-postgres) and the Celery executor (dagster-celery)
# with a Redis broker, so that steps -- each SfM tile among them -- run on any Celery worker. Every process (the
# daemon or `farmmap` launching runs, and each worker) needs the same environment: FARMMAP_PROFILE=cluster, the
# variables below, and the same FARMMAP_SURVEYS / FARMMAP_WORK / FARMMAP_STORE on a shared file system (or an
# fsspec store URL). `make test-cluster` starts all of it on loopback; README "Scale-out" has the Kubernetes path.
instance:
  telemetry: {enabled: false}
  python_logs:
    managed_python_loggers: [farmmap]
  storage:
    postgres:
      # postgresql+psycopg2://USER:PASSWORD@HOST:PORT/DB. The driver must be named: SQLAlchemy 2.1 takes psycopg 3 for
      # a bare postgresql:// URL, and dagster-postgres's queries are written for psycopg2 (which it installs).
      postgres_url: {env: FARMMAP_PG_URL}
executor:
  celery:
    broker: {env: FARMMAP_CELERY_BROKER}     # e.g. redis://127.0.0.1:6379/0
    backend: {env: FARMMAP_CELERY_BACKEND}   # e.g. redis://127.0.0.1:6379/1
    config_source:
      worker_prefetch_multiplier: 1          # one step per worker at a time: steps are long and CPU-bound
      task_acks_late: true
