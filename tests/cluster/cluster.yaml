# The config of the cluster test (scripts/test-cluster.sh), on top of the quick preset, for its cluster and its
# local run alike: tiles small enough that a 20 s survey has two, fanned out to the workers. The two runs are
# compared file by file, which holds because pycolmap runs on one thread by default (sfm.deterministic).
sfm:
  tile_keyframes: 26
  tile_overlap: 8
