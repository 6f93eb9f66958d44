# Paper experiment (b): seven modules in a horizontally placed "μ" (all orientation 0, θ = 90°).
#
#   y=2   M1 M2 M3 M4        the μ lying on its side: the bowl M4-M3-M5-M6-M7 opens to
#   y=1         M5           the right (arms M4 and M7), the stem M3-M2-M1 runs on to the
#   y=0         M6 M7        left past the bowl (the descender)
#
# Root M1 (far end of the descender, never moves); see docs/demos.md.
fleet: {name: mu_seven, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 2], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 2], orientation: 0, theta_deg: 90}
  - {id: 3, cell: [2, 2], orientation: 0, theta_deg: 90}
  - {id: 4, cell: [3, 2], orientation: 0, theta_deg: 90}
  - {id: 5, cell: [2, 1], orientation: 0, theta_deg: 90}
  - {id: 6, cell: [2, 0], orientation: 0, theta_deg: 90}
  - {id: 7, cell: [3, 0], orientation: 0, theta_deg: 90}
connections: lattice
gateways:
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2, 3, 4, 5, 6, 7]}
