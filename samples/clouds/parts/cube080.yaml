# An 80 mm cube with four holes of three diameters, off-centre so that no rotation
# of the cube maps the pattern onto itself. Frame at the cube centre, axes along the edges.
name: cube080
units: mm
size: [80, 80, 80]
holes:
  - {id: A, center: [10.0, -6.0, 40.0], axis: [0, 0, -1], diameter: 12.0, depth: 18}   # top
  - {id: B, center: [-40.0, -8.0, 7.0], axis: [1, 0, 0], diameter: 10.0, depth: 18}    # -x face
  - {id: C, center: [6.0, 40.0, -9.0], axis: [0, -1, 0], diameter: 12.0, depth: 18}    # +y face
  - {id: D, center: [-7.0, -40.0, 8.0], axis: [0, 1, 0], diameter: 8.0, depth: 15}     # -y face
