# The cube of recipes/scan_registered_cube.yaml: a 4 in cube whose four 15.748 mm
# holes (for the 15.24 mm pin) sit off-centre on the faces the robot reaches (top,
# the face toward the robot, both sides), so the scan tells every rotation apart.
# Named "cube" like the tracker model of the part in the simulated cell.
name: cube
units: mm
size: [101.6, 101.6, 101.6]
holes:
  - {id: H1, center: [12.0, -10.0, 50.8], axis: [0, 0, -1], diameter: 15.748, depth: 25}   # top
  - {id: H2, center: [-50.8, 12.0, -8.0], axis: [1, 0, 0], diameter: 15.748, depth: 25}    # toward the robot
  - {id: H3, center: [-10.0, -50.8, 10.0], axis: [0, 1, 0], diameter: 15.748, depth: 25}   # right side
  - {id: H4, center: [9.0, 50.8, -12.0], axis: [0, -1, 0], diameter: 15.748, depth: 25}    # left side
