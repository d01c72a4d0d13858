description: >
  Report section 4.5.2 (Table 4.5): the same robot with the Vertical heuristic at each
  action-cost weight.
maps: [../../maps/jetbot-arena.yaml]
starts:
  - name: single
    poses: [[-2.1, -1, 90]]
cell_sizes: [0.2]
params:
  plan: {planner: greedy, heuristics: [vertical]}  # the report's planner
sweep:
  plan:
    weights: [[0.1], [0.25], [0.5], [0.75], [1.0], [1.5]]
pictures: true
