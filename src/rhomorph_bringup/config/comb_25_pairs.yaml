# 4 forward pivots (one per tooth), then 2 reverse pivots
# (the first teeth back): written by scripts/make_comb_fleets.py.
pairs:
- connect: [12, 1, 13, 0]
  disconnect: [11, 2, 13, 3]
- connect: [16, 1, 17, 0]
  disconnect: [15, 2, 17, 3]
- connect: [20, 1, 21, 0]
  disconnect: [19, 2, 21, 3]
- connect: [24, 1, 25, 0]
  disconnect: [23, 2, 25, 3]
- connect: [11, 2, 13, 3]
  disconnect: [12, 1, 13, 0]
- connect: [15, 2, 17, 3]
  disconnect: [16, 1, 17, 0]
