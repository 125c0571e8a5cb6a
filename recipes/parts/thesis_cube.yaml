# The thesis's cube (§5.4, Fig. 5.20): a 4 in (101.6 mm) cube with 0.620 in
# (15.748 mm) holes; one hole on each of four faces. Frame at the cube centre,
# axes along its edges. The pin on the tool is 15.24 mm (0.254 mm radial clearance).
name: cube
units: mm
size: [101.6, 101.6, 101.6]
holes:
  - {id: H1, center: [0.0, 0.0, 50.8], axis: [0, 0, -1], diameter: 15.748, depth: 25}   # top face
  - {id: H2, center: [-50.8, 0.0, 0.0], axis: [1, 0, 0], diameter: 15.748, depth: 25}   # face toward the robot
  - {id: H3, center: [0.0, -50.8, 0.0], axis: [0, 1, 0], diameter: 15.748, depth: 25}   # right side
  - {id: H4, center: [0.0, 50.8, 0.0], axis: [0, -1, 0], diameter: 15.748, depth: 25}   # left side
