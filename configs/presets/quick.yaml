# A short demo survey (about 20 s of driving) for tests and smoke runs.
simulate:
  duration_s: 20.0
