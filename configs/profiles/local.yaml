# The local profile (the default): one machine, sqlite storage under DAGSTER_HOME.
# `farmmap map` runs a date in-process; runs the daemon launches (sensor, schedule, UI) use the multiprocess
# executor with forkserver workers (each step a process forked from a warm server that has imported the stack once).
# FARMMAP_PROFILE=local (or unset) selects it; workflows/profiles.py reads it.
instance:                     # $DAGSTER_HOME/dagster.yaml
  telemetry: {enabled: false}
  python_logs:
    managed_python_loggers: [farmmap]   # the structured run events (pipeline.runlog) in each run's event log
executor:
  multiprocess:
    max_concurrent: 2         # steps at once; pycolmap and open3d use every core of a step
    start_method:
      forkserver: {}
