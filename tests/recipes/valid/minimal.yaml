# The smallest useful recipe: teach the user frame, teach the approach pose of
# the one hole relative to the tracked part, insert.
schema_version: 1
name: minimal
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part:
  holes:
    - {id: H1, center: [0, 0, 50.8], axis: [0, 0, -1]}
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0]}
  - teach_approach:
  - insert:
