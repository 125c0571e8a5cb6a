# The moving-cube job with the OpenCV stereo tracker reading the sample image pairs
# in place of the simulated C-Track. File names are relative to this file's folder
# (the tracker's, like `part:`):
#
#   dpc validate samples/stereo/stereo_tracker.yaml
#
# The images do not follow the simulated robot, so this recipe checks the wiring and
# the configuration (a real cell points `cameras:` at two cv2.VideoCapture devices).
schema_version: 1
name: stereo_tracker_example
description: Moving-cube job with the stereo tracker on the sample image pairs.
seed: 1
clock: simulated

devices:
  tracker:
    plugin: stereo
    config:
      calibration: converging/calib.yml
      models:
        tool: converging/models/tool.yaml
        cube: converging/models/cube.yaml
      images:
        left: "converging/pairs/*_left.png"
        right: "converging/pairs/*_right.png"
        loop: true
      rate_hz: 29
      # cameras: {left: 0, right: 1, width: 2448, height: 2048}   # live cameras instead of images
  robot:
    plugin: sim

controller:
  plugin: deadbeat

models: {tool: tool, part: cube}
part: ../../recipes/parts/thesis_cube.yaml

filter:
  kind: mean
  window: 4
wait:
  strategy: until_consumed
tolerance:
  position_mm: 0.05
  orientation_deg: 0.05

steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_approach: {holes: all, standoff_mm: 5, samples: 30}
  - insert: {holes: all, depth_mm: 20, control: pose}
