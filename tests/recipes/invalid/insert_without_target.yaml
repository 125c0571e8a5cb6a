schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: thesis_cube.part.yaml
uframe: [0, 0, 0, 0, 0, 0]
steps:
  - insert: {holes: [H1]}
  - teach_approach: {holes: [H1]}
  - insert: {holes: [H1, H2]}
