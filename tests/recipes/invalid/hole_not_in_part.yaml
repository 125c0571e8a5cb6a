schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: thesis_cube.part.yaml
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0]}
  - teach_approach: {holes: [H1, H2]}
  - insert: {holes: [H1, h2, H9, H1]}
