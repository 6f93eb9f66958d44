# Target shape for (b): the 7-module "F" lying on its side (docs/demos.md), in the root M1's
# lattice frame (placement exact: M1 stays at (0, 2)). `plan` / `reconfigure --to` / `make demo`
# plan the μ -> F sequence from this file. Top row = y 2.
placement: exact
rows: |
  ####
  ..##
  ...#
