# A 150 × 100 × 60 mm block with three holes of 15.748 mm on its top face (the
# thesis's hole size, so the 15.24 mm pin has 0.254 mm radial clearance). Frame at
# the block centre, axes along its edges; the top face is +z (z = 30 mm).
name: block
units: mm
size: [150, 100, 60]
holes:
  - {id: B1, center: [-45.0, 0.0, 30.0], axis: [0, 0, -1], diameter: 15.748, depth: 25}
  - {id: B2, center: [0.0, 20.0, 30.0], axis: [0, 0, -1], diameter: 15.748, depth: 25}
  - {id: B3, center: [45.0, 0.0, 30.0], axis: [0, 0, -1], diameter: 15.748, depth: 25}
