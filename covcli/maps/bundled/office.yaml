# A cluttered office floor: a corridor, three rooms whose doors are exactly one cell wide, desks,
# a pillar and a narrow gap between two desk rows. Robot radius 0.15 m, cells of 0.3 m: the door
# centres sit on cell centres (x = 0.15 + 0.3 k), so each door is a one-cell passage.
covcli_map: 1
name: office
description: 9 m x 6 m office, one-cell doors and passages, 0.1 m walls.
bounds: {xmin: 0, ymin: 0, xmax: 9, ymax: 6}
boundary_is_wall: true
robot_radius: 0.15
cell_size: 0.3
wall_width: 0.1
walls:
  # wall between the rooms (below) and the corridor, doors centred at x = 1.65, 4.65, 7.65
  - [[0.0, 2.4], [1.42, 2.4]]
  - [[1.88, 2.4], [4.42, 2.4]]
  - [[4.88, 2.4], [7.42, 2.4]]
  - [[7.88, 2.4], [9.0, 2.4]]
  # room dividers
  - [[3.0, 0.0], [3.0, 2.4]]
  - [[6.0, 0.0], [6.0, 2.4]]
  # corridor wall towards the open-plan area, one door at x = 4.65 and one at x = 0.45
  - [[0.68, 3.6], [4.42, 3.6]]
  - [[4.88, 3.6], [9.0, 3.6]]
obstacles:
  # desks in the rooms
  - {rectangle: [0.6, 0.3, 2.1, 1.0]}
  - {rectangle: [3.75, 0.6, 5.25, 1.1]}
  - {rectangle: [6.6, 0.9, 8.4, 1.5]}
  # two desk rows in the open-plan area with a one-cell gap between them (x = 4.35 .. 4.95)
  - {rectangle: [1.2, 4.3, 4.35, 4.9]}
  - {rectangle: [4.95, 4.3, 8.0, 4.9]}
  # a pillar and a cabinet
  - {circle: [7.5, 5.4], radius: 0.2}
  - [[0.0, 5.4], [0.9, 5.4], [0.9, 6.0], [0.0, 6.0]]
start_sets:
  three: [[0.45, 1.35, 90], [4.65, 3.0, 0], [8.55, 5.55, 180]]
  rooms: [[1.65, 1.65, -90], [4.65, 1.65, -90], [7.65, 0.45, 90]]
