# (b): "μ" -> "F", both horizontally placed. Two morphpivotings about the lattice point (3, 1):
# 1. M7 pivots from (3, 0) into the bowl's gap (3, 1): connect M5.P1–M7.P2, release M6.P1–M7.P3
#    (at the end M7.P1 meets M4.P0 and latches by itself: the normally-on magnets capture it).
# 2. M6 pivots from (2, 0) to (3, 0): connect M6.P1–M7.P3, release M5.P0–M6.P2.
pairs:
  - {connect: [5, 1, 7, 2], disconnect: [6, 1, 7, 3]}
  - {connect: [6, 1, 7, 3], disconnect: [5, 0, 6, 2]}
