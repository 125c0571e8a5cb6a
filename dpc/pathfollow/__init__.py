"""Following a path while moving: geometry (lines, arcs, polylines in the part frame),
the robot capability for modal path correction, the tracker-rate predictor and the
path-correction loop (issue 16; the thesis's first future work, §7.2).

- :mod:`dpc.pathfollow.geometry`: segments, tool orientation, speed profile, timed path;
- :mod:`dpc.pathfollow.statements`: a path as a controller's linear/circular motion
  statements and back (the robot plugins write them in their wire formats);
- :mod:`dpc.pathfollow.device`: :class:`~dpc.pathfollow.device.PathFollower` (modal DPM)
  and :class:`~dpc.pathfollow.device.PathGroundTruth` (simulation only);
- :mod:`dpc.pathfollow.predictor`: latency compensation from the commanded motion;
- :mod:`dpc.pathfollow.loop`: the loop that streams corrections along the path;
- :mod:`dpc.pathfollow.params`: the recipe keys; the step is :mod:`dpc.steps.follow_path`.
"""
