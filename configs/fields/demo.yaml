# The bundled synthetic strip-cropping field that `farmmap simulate` renders.
# Placed at the West Madison Agricultural Research Station (seed 000's site).
field: demo
origin: {lat: 43.0607, lon: -89.5315, alt: 290.0}   # ENU origin, WGS84
boundary:                                           # the field's outline (WGS84), ~34 x 22 m
  - [43.06061, -89.53159]
  - [43.06061, -89.53117]
  - [43.06081, -89.53117]
  - [43.06081, -89.53159]
cell_sizes_m: [0.3, 0.6]
destinations:
  shed: {x: 22.0, y: 4.0}
  row-1-east: {x: 12.0, y: 1.5}
  row-3-west: {x: 1.0, y: 6.0}
edge_nodes:
  node-west: {polygon: [[-4, -4], [8, -4], [8, 14], [-4, 14]], margin_m: 2.0}
  node-east: {polygon: [[8, -4], [26, -4], [26, 14], [8, 14]], margin_m: 2.0}
