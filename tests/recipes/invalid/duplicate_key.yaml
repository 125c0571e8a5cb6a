schema_version: 1
name: twice
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
  tracker: {plugin: ctrack}
part: thesis_cube.part.yaml
steps:
  - insert: {depth_mm: 20, depth_mm: 25}
