description: >
  Report section 3.4.1 / 4.4.1 (Tables 3.3 and 4.1): three robots on the arena at 0.6 m cells,
  from every three-robot start set of the map. ip1 to ip6 are matched to start sets in tables.py.
maps: [../../maps/jetbot-arena.yaml]
starts:
  - set: [good, good-overlapping, two-left-one-right, all-middle, all-right, bad, all-middle-down,
          middle-cluster, bad-for-0.2]
cell_sizes: [0.6]
pictures: true
