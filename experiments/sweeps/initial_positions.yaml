description: >
  Report section 3.4.1 / 4.4.1 (Tables 3.3 and 4.1): three robots on the arena at 0.6 m cells,
  from every three-robot start set of the map. ip1 to ip6 are matched to start sets in tables.py.
maps: [../../maps/jetbot-arena.yaml]
starts:
  # every three-robot start set of the map that fits at 0.6 m: good-overlapping puts two robots
  # in one cell and middle-cluster one on a blocked cell there (the sweep would be refused)
  - set: [good, two-left-one-right, all-middle, all-right, bad, all-middle-down, bad-for-0.2]
cell_sizes: [0.6]
params:
  plan: {planner: greedy}  # the report's planner, said explicitly
pictures: true
