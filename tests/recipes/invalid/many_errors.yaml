schema_version: 1
name: 2016
clock: sim
devices:
  tracker: {plugin: sim}
filter: {kind: median, window: 0}
part: thesis_cube.part.yaml
rounds: 2.5
steps:
  - insert: {holes: 5, control: positoin, depth_mm: -1, retract: maybe}
