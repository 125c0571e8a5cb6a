# The part description lives in its own file, relative to this one.
schema_version: 1
name: part_file
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: thesis_cube.part.yaml
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0]}
  - teach_approach: {holes: [H1, H3]}
  - insert: {holes: [H3, H1], depth_mm: 15}
