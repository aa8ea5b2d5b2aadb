# A short demo survey (about 20 s of driving) for tests and smoke runs.
# Two sweeps per query station instead of eight: the L-PC still grows (1 -> 2 sweeps) and is tracked, and the
# smoke runs' L-PC evaluation, most of their lidar time, takes a quarter of it (a 20 s survey maps too little of
# the field for its stations' L-PCs to verify anyway).
simulate:
  duration_s: 20.0
  query_sequence_sweeps: 2
