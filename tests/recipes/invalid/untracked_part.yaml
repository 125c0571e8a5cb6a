schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
models: {part: null}
part: thesis_cube.part.yaml
uframe: [0, 0, 0, 0, 0, 0]
steps:
  - teach_approach:
  - insert:
