# The config of the cluster test (scripts/test-cluster.sh), on top of the quick preset, for its cluster and its
# local run alike: one pycolmap thread, so that the two runs can be compared file by file (multithreaded matching
# and mapping are not deterministic), and tiles small enough that a 20 s survey has two, fanned out to the workers.
sfm:
  num_threads: 1
  tile_keyframes: 26
  tile_overlap: 8
