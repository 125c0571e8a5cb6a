schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
nmae: typo
tracker: {plugin: sim}
part: thesis_cube.part.yaml
uframe: [0, 0, 0, 0, 0, 0]
steps:
  - probe_holes:
  - insert: {control: position}
