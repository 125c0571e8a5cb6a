# A small valid recipe: the simulated cell, one hole of an inline cube.
schema_version: 1
name: one_hole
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
  holes:
    - {id: H1, center: [0.0, 0.0, 50.8], axis: [0, 0, -1], diameter: 15.748, depth: 25}
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 10}
  - teach_approach: {holes: [H1], standoff_mm: 5, samples: 20}
  - insert: {holes: [H1], depth_mm: 20, control: pose}
