# The bundled synthetic strip-cropping field that `farmmap simulate` renders.
# Placed at the West Madison Agricultural Research Station (seed 000's site).
# Layout (field ENU metres, stages/simulate/config.py FieldLayout): four 10 m rows
# (cabbage, bean, cabbage, bean) at y = 1, 3, 5, 7 from x = 1 to 11; the robot's
# lanes half-way between them (y = 2, 4, 6); a shed at x 18..22, y 2..6; a ditch
# along y -4..-2.8; marker posts at the row ends.
field: demo
origin: {lat: 43.0607, lon: -89.5315, alt: 290.0}   # ENU origin, WGS84
boundary:                                           # ENU x -6..26, y -6..12 (32 x 18 m)
  - [43.060646, -89.531574]
  - [43.060646, -89.531181]
  - [43.060808, -89.531181]
  - [43.060808, -89.531574]
cell_sizes_m: [0.3, 0.6]
destinations:
  shed: {x: 17.4, y: 4.0}          # in front of the shed's west wall
  row-1-east: {x: 11.5, y: 2.0}    # lane beside the east end of row 1
  row-3-west: {x: 0.5, y: 6.0}     # lane beside the west end of row 3
edge_nodes:
  node-west: {polygon: [[-6, -6], [7, -6], [7, 12], [-6, 12]], margin_m: 2.0}
  node-east: {polygon: [[7, -6], [26, -6], [26, 12], [7, 12]], margin_m: 2.0}
