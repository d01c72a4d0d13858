description: >
  Report section 4.5.1 (Table 4.4): one robot at (-2.1, -1, 90 deg), 0.2 m cells, each heuristic
  at action-cost weight 0.1 (one planner candidate per job).
maps: [../../maps/jetbot-arena.yaml]
starts:
  - name: single
    poses: [[-2.1, -1, 90]]
cell_sizes: [0.2]
params:
  plan: {planner: greedy, weights: [0.1]}  # the report's planner
sweep:
  plan:
    heuristics: [[vertical], [horizontal], [chebyshev], [manhattan], [euclidean], [diagonal-right],
                 [diagonal-left], [diagonal-both], [horizontal-vertical], ["null"]]
pictures: true
