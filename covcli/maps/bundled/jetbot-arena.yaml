# The JetBot test arena of the source report (its Figure 2.1): 6 m x 3 m of lab floor with walls of
# 5 cm floor tape. End points were measured by motion capture; covcli's frame is x right, y up, in
# metres, centred on the arena. Written for covcli from the published measurements.
covcli_map: 1
name: jetbot-arena
description: Semester-project test arena, 22 tape walls, JetBot robots of radius 0.10 m.
bounds: {xmin: -3.0, ymin: -1.5, xmax: 3.0, ymax: 1.5}
# Tape on an open floor: the robots may overhang the bounds, only cell centres must lie inside.
# This is what the report's cell counts assume (39, 64, 85, 173, 306 free cells at 0.6 ... 0.2 m).
boundary_is_wall: false
robot_radius: 0.10
wall_width: 0.05
walls:
  # outer tape, with the arena's openings left open
  - [[-2.998, -1.498], [-3.0, 0.001]]
  - [[-3.001, 1.051], [-3.0, 1.494]]
  - [[-3.0, 1.494], [-0.43, 1.493]]
  - [[0.374, 1.494], [2.998, 1.497]]
  - [[2.999, 0.002], [2.998, 1.497]]
  - [[2.999, -1.498], [2.999, -1.05]]
  - [[0.5, -1.496], [2.999, -1.498]]
  - [[-0.75, -1.496], [-0.299, -1.495]]
  - [[-2.998, -1.498], [-1.553, -1.498]]
  # inner tape
  - [[-2.382, -0.481], [-1.356, 0.879]]
  - [[-1.553, -1.498], [-1.551, -0.7]]
  - [[-0.429, 1.018], [-0.43, 1.493]]
  - [[-1.04, 0.141], [-0.524, -0.269]]
  - [[-0.526, -1.496], [-0.524, -0.269]]
  - [[-0.524, -0.269], [0.008, -0.261]]
  - [[0.008, -0.261], [0.008, 0.48]]
  - [[0.008, 0.011], [0.486, 0.011]]
  - [[0.859, -1.496], [0.86, -0.492]]
  - [[0.613, 0.922], [2.093, 0.924]]
  - [[1.084, 0.26], [2.093, 0.26]]
  - [[2.094, -0.665], [2.093, 0.924]]
  - [[2.103, -0.685], [2.414, -0.931]]
# Start poses [x, y, heading_deg] of the report's experiments (use with --start-set NAME).
start_sets:
  good: [[-2.1, -1, 90], [0.6, 0.2, -90], [2.6, -1.2, 180]]
  good-overlapping: [[-2.1, -1, 90], [-2.1, -1.1, -90], [2.7, -1.3, 180]]
  two-left-one-right: [[-2.1, -1, 90], [-2.7, 0.9, -90], [1, 1.2, 180]]
  all-middle: [[1, 0, 90], [0.5, 0.5, -90], [1.5, 0, 180]]
  all-right: [[2.7, 0, 90], [2.7, 0.52, -90], [2.7, -0.5, 180]]
  bad: [[0, -1, 90], [0.6, 0.2, -90], [2.7, -1.3, 180]]
  all-middle-down: [[-0.2, -1, 90], [0.1, -1.3, -90], [0.6, -0.2, 180]]
  middle-cluster: [[0.3, 0.2, 90], [0.6, 0.2, -90], [0.6, -0.2, 180]]
  bad-for-0.2: [[0, -1, 90], [0.6, -0.2, -90], [2.7, -1.1, 180]]
  five-middle-down: [[-0.2, -0.8, 90], [0.1, -1.3, -90], [-0.2, -1.3, 90], [0.1, -0.8, -90], [0.6, -0.2, 180]]
  six-spread: [[-2.5, -0.8, 90], [0.1, -1.3, -90], [2.5, 1, -90], [0.6, -0.2, 180], [-2.5, 1, 180], [2.5, -1, -90]]
  seven-spread: [[-2.5, -0.8, 90], [0.1, -1.3, -90], [2.5, 1, -90], [0.6, -0.2, 180], [-2.5, 1, 180], [2.7, -1, -90], [-1, -1, -90]]
  six-middle-down: [[-0.2, -0.8, 90], [0.2, -1.3, -90], [-0.2, -1.3, 90], [2.5, 1, -90], [0.6, -0.2, 180], [-2.5, 1, 180]]
