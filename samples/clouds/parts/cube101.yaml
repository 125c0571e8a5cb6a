# A 4 in (101.6 mm) cube like the thesis's, but with an asymmetric hole pattern:
# the thesis cube's four centred holes are symmetric under a 180° turn (H1↔H2,
# H3↔H4), so no scan could tell them apart.
name: cube101
units: mm
size: [101.6, 101.6, 101.6]
holes:
  - {id: H1, center: [12.0, -8.0, 50.8], axis: [0, 0, -1], diameter: 15.748, depth: 25}   # top
  - {id: H2, center: [-50.8, -10.0, 10.0], axis: [1, 0, 0], diameter: 12.0, depth: 25}    # -x face
  - {id: H3, center: [10.0, 50.8, -5.0], axis: [0, -1, 0], diameter: 15.748, depth: 25}   # +y face
  - {id: H4, center: [-8.0, -50.8, 12.0], axis: [0, 1, 0], diameter: 10.0, depth: 20}     # -y face
