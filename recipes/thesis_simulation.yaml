# Thesis §4.3: the simulation of the pose controller. The tool servos to the
# desired pose of eq. 4.12a with Ts = Tc = 34.48 ms (a correction on every frame),
# once with unity feedback ("without PID") and once with the Table 4.2 PID; the
# report gives the integral of squared error per axis (Table 4.3) of each run.
# As in the Simulink model the robot follows offsets without a rate limit and the
# sensor is perfect; the simulated robot's kinematic errors play the part of the
# Jacobian uncertainty of eq. 4.12b.
schema_version: 1
name: thesis_simulation
description: Thesis §4.3 — desired pose eq. 4.12a, ISE with and without PID (Table 4.3).
seed: 1
clock: simulated

devices:
  tracker:
    plugin: sim
    config: {noise_scale: 0.0, latency_s: 0.0, dropout_prob: 0.0}
  robot:
    plugin: sim
    config:
      uframe2world: [0, 0, 0, 0, 0, 0]   # eq. 4.12a is given in the robot base frame
      max_mm_per_itp: 50.0               # an ideal joint loop, as in the Simulink model
      max_deg_per_itp: 10.0

controller:
  plugin: pid
  config: {interval: measured}   # Ts = Tc: the offset rate is integrated over the 34.48 ms frame
models: {tool: tool, part: cube}
part: parts/thesis_cube.yaml
filter: {kind: mean, window: 1}
wait: {strategy: none}
safety: {max_step_mm: 10, max_step_deg: 5, max_total_mm: 10, max_total_deg: 5}

steps:
  - teach_uframe: {origin: [579.7, 165.0, -300.0, 180, 0, 0], distance_mm: 100, samples: 1}
  - servo:
      label: without_pid
      target: [579.7, 165.0, -300.0, 60, -60, 45]
      start_offset: [0.0, -0.316, -0.453, -0.965, -2.399, -1.025]
      duration_s: 6.0
      controller:
        plugin: pid
        config:
          interval: measured
          gains:
            x: {kp: 1.0, ki: 0.0, kd: 0.0}
            y: {kp: 1.0, ki: 0.0, kd: 0.0}
            z: {kp: 1.0, ki: 0.0, kd: 0.0}
            w: {kp: 1.0, ki: 0.0, kd: 0.0}
            p: {kp: 1.0, ki: 0.0, kd: 0.0}
            r: {kp: 1.0, ki: 0.0, kd: 0.0}
  - servo:
      label: with_pid
      target: [579.7, 165.0, -300.0, 60, -60, 45]
      start_offset: [0.0, -0.316, -0.453, -0.965, -2.399, -1.025]
      duration_s: 6.0
