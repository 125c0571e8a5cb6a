schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: thesis_cube.part.yaml
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 0.15 m}
  - teach_approach: {standoff_mm: 5mm}
  - insert: {depth_mm: 20mm}
