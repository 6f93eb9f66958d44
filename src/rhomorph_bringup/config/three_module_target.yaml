# Target shape for (a): the paper's 3-module morphpivoting ends with M3 in cell (1, 1)
# (docs/demos.md). Any placement of the L: `translate`.
placement: translate
rows: |
  .#
  ##
