# An L-shaped open room with a few pillars and a table: the easy case, where any coverage planner
# should reach almost no overlap. Robot radius 0.2 m, so the default cell is 0.4 m.
covcli_map: 1
name: open-room
description: L-shaped room, 8 m x 6 m overall, three round pillars and one table.
boundary: [[0, 0], [8, 0], [8, 3.6], [4.8, 3.6], [4.8, 6], [0, 6]]
boundary_is_wall: true
robot_radius: 0.2
obstacles:
  - {circle: [2.0, 2.0], radius: 0.25}
  - {circle: [6.0, 1.6], radius: 0.25}
  - {circle: [2.0, 4.4], radius: 0.25}
  - {rectangle: [3.0, 3.0, 4.2, 3.8]}
start_sets:
  two: [[0.6, 0.6, 0], [7.4, 0.6, 180]]
  three: [[0.6, 0.6, 0], [7.4, 3.0, 180], [0.6, 5.4, -90]]
