# A 120 mm cube with five holes on five faces (the bottom has one too).
name: cube120
units: mm
size: [120, 120, 120]
holes:
  - {id: A, center: [-15.0, 10.0, 60.0], axis: [0, 0, -1], diameter: 15.748, depth: 25}  # top
  - {id: B, center: [60.0, 12.0, -10.0], axis: [-1, 0, 0], diameter: 12.0, depth: 25}    # +x face
  - {id: C, center: [14.0, -60.0, 8.0], axis: [0, 1, 0], diameter: 15.748, depth: 25}    # -y face
  - {id: D, center: [-10.0, -12.0, -60.0], axis: [0, 0, 1], diameter: 10.0, depth: 20}   # bottom
  - {id: E, center: [-60.0, 0.0, -14.0], axis: [1, 0, 0], diameter: 12.0, depth: 25}     # -x face
