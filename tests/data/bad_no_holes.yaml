# A small valid recipe: the simulated cell, one hole of an inline cube.
schema_version: 1
name: bad_no_holes
seed: 5
clock: simulated
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
controller: {plugin: deadbeat}
models: {tool: tool, part: cube}
part:
  name: cube
  size: [101.6, 101.6, 101.6]
  holes: []  # <- defect
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 10}
