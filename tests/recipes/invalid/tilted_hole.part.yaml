name: tilted
size: [100, 100, 60]
holes:
  - id: A
    center: [0, 0, 30]
    axis: [0, 0.2, -1]
