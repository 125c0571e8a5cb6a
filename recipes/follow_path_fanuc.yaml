# Path correction while moving (issue 16) with the robot behind the Fanuc DPM protocol:
# `robot: fanuc_dpm` sends each path to the controller as motion statements (L / C
# between `Track DPM[2]` and `Track End`, modal DPM in the user frame) and streams the
# offsets while it runs. Here the controller is the loopback emulator, started
# in-process on 127.0.0.1 around the simulated M-20iA of the simulated cell (its
# kinematic errors and the nominal arm dynamics: the same path interpolation as the
# `sim` robot of recipes/follow_path.yaml), so everything runs in real time
# (`clock: real`): 8 ms ITPs, the $INI_OFS mailbox, the schedule's per-ITP limits.
#
#   dpc run recipes/follow_path_fanuc.yaml
#   dpc run recipes/follow_path_fanuc.yaml --set steps.2.follow_path.speed_mm_s=50
#
# Against a real controller (or `dpc emulate fanuc-dpm --port 59002` in another shell),
# drop `emulator:` and give `host`/`port`; the tracker must then be a real one too.
schema_version: 1
name: follow_path_fanuc
description: A line along the cube's top edge and a circle round a hole, corrected while moving, through the Fanuc DPM protocol (loopback emulator).
seed: 1
clock: real

devices:
  tracker:
    plugin: sim
    config:
      dynamics: nominal   # 29 Hz, 50 ms pipeline latency, AR(1) noise
  robot:
    plugin: fanuc_dpm
    config:
      max_offset_mm: 8.6
      max_offset_deg: 2.0
      emulator:
        dynamics: nominal   # 16 ms dead time, 33 ms servo lag, 10 Hz mode, 0.02 mm backlash
        robot:
          settle_s: 0.1

models: {tool: tool, part: cube}
part: parts/thesis_cube.yaml

estimator:
  response: nominal       # the cell's response model the path predictor uses
safety:
  max_step_mm: 10
  max_step_deg: 2
  max_total_mm: 10
  max_total_deg: 2
  tracking_timeout_s: 0.5

steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [170, 0, 0], [180, 10, 0], [190, -5, 30], [175, -10, -30]]
      max_rms_mm: 4.0
  - follow_path:
      id: top_edge
      segments:
        - line: {start: [-50, 50.8, 50.8], end: [50, 50.8, 50.8]}   # along the top edge
      speed_mm_s: 20
      standoff_mm: 5
      tool_z: [0, 0, -1]
      lead_in_mm: 10
      tolerance_mm: 0.1
  - follow_path:
      id: circle_H1
      segments:
        - arc: {hole: H1, radius_mm: 40, sweep_deg: 360}   # round the top hole
      speed_mm_s: 20
      standoff_mm: 5
      lead_in_mm: 10
      tolerance_mm: 0.1
