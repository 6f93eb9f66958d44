# (a): connect M2.P1 (north) with M3.P0 (east), then release M1.P2–M3.P3.
pairs:
  - {connect: [2, 1, 3, 0], disconnect: [1, 2, 3, 3]}
