description: >
  Issues 14 and 15 beside the report: the arena's experiments with the report's greedy planner and
  covcli's improved one, each on the cell-balanced division (the report's) and on the
  time-balanced one (`--balance time`); robots turn in place at 90 deg/s, so that mission times
  count turning as the JetBots do.
maps: [../../maps/jetbot-arena.yaml]
starts:
  - set: [good, seven-spread, six-middle-down]
cell_sizes: [0.2, 0.3, 0.4, 0.5, 0.6]
params:
  trajectory: {max_turn_rate: 90}
sweep:
  plan:
    planner: [greedy, improved]
  divide:
    balance: [cells, time]
pictures: false
