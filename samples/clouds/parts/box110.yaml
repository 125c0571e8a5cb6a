# A 110 × 95 × 85 mm block (not a cube: only 4 rotations map the box onto itself).
name: box110
units: mm
size: [110, 95, 85]
holes:
  - {id: A, center: [20.0, -10.0, 42.5], axis: [0, 0, -1], diameter: 15.748, depth: 22}  # top
  - {id: B, center: [-55.0, 12.0, 5.0], axis: [1, 0, 0], diameter: 12.0, depth: 22}      # -x face
  - {id: C, center: [-15.0, 47.5, -8.0], axis: [0, -1, 0], diameter: 10.0, depth: 20}    # +y face
