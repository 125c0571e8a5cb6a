# The thesis cube: 4 in, one 0.620 in hole on each of four faces.
name: cube
size: [101.6, 101.6, 101.6]
holes:
  - {id: H1, center: [0, 0, 50.8], axis: [0, 0, -1]}
  - {id: H2, center: [-50.8, 0, 0], axis: [1, 0, 0]}
  - {id: H3, center: [0, -50.8, 0], axis: [0, 1, 0]}
  - {id: H4, center: [0, 50.8, 0], axis: [0, -1, 0]}
