description: >
  Report section 3.4.3 / 4.4.3 (Tables 3.5 and 4.3): seven well-spread robots (mg1 to mg3) and six
  robots whose fifth blocks the first three (mb1 to mb3), at 0.2, 0.4 and 0.6 m cells.
maps: [../../maps/jetbot-arena.yaml]
starts:
  - set: [seven-spread, six-middle-down]
cell_sizes: [0.2, 0.4, 0.6]
params:
  plan: {planner: greedy}  # the report's planner, said explicitly
pictures: true
