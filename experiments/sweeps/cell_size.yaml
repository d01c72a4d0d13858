description: >
  Report section 3.4.2 / 4.4.2 (Tables 3.4 and 4.2): the `good` three-robot starts at cell sizes
  0.2, 0.3, 0.4 and 0.5 m (cs1 to cs4; 0.6 m is ip1).
maps: [../../maps/jetbot-arena.yaml]
starts:
  - set: good
cell_sizes: [0.2, 0.3, 0.4, 0.5]
params:
  plan: {planner: greedy}  # the report's planner, said explicitly
pictures: true
