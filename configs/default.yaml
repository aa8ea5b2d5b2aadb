# farmmap defaults. Every key is documented where its model declares it
# (`farmmap config show` prints the resolved values; see README "Config").
# Sections: validate (pipeline.survey), simulate (stages.simulate),
# ingest (stages.ingest), keyframes (stages.keyframes).
validate:
  max_jump_m: 100.0          # a GNSS jump longer than this between consecutive fixes is an input error
simulate:
  seed: 0
  gnss_noise: standard       # 'rtk' (2 cm) or 'standard' (~2 m): the demo season's accuracy targets use standard
keyframes:
  min_parallax_px: 18.0
  min_overlap: 0.6
grid:
  max_bridge_m: 3.0          # consecutive keyframes farther apart than this are not joined into a path
