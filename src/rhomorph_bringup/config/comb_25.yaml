# Comb of 25 modules: a spine along y = 0 with 4 teeth (the paper's
# three-module experiment on a stem, above and below); see rhomorph_planner/comb.py.
# Written by scripts/make_comb_fleets.py. Every adjacent face latched.
fleet: {name: comb_25, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 0], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 0], orientation: 0, theta_deg: 90}
  - {id: 3, cell: [2, 0], orientation: 0, theta_deg: 90}
  - {id: 4, cell: [3, 0], orientation: 0, theta_deg: 90}
  - {id: 5, cell: [4, 0], orientation: 0, theta_deg: 90}
  - {id: 6, cell: [5, 0], orientation: 0, theta_deg: 90}
  - {id: 7, cell: [6, 0], orientation: 0, theta_deg: 90}
  - {id: 8, cell: [7, 0], orientation: 0, theta_deg: 90}
  - {id: 9, cell: [8, 0], orientation: 0, theta_deg: 90}
  - {id: 10, cell: [1, 1], orientation: 0, theta_deg: 90}
  - {id: 11, cell: [1, 2], orientation: 0, theta_deg: 90}
  - {id: 12, cell: [2, 2], orientation: 1, theta_deg: 90}
  - {id: 13, cell: [1, 3], orientation: 1, theta_deg: 90}
  - {id: 14, cell: [1, -1], orientation: 2, theta_deg: 90}
  - {id: 15, cell: [1, -2], orientation: 2, theta_deg: 90}
  - {id: 16, cell: [0, -2], orientation: 3, theta_deg: 90}
  - {id: 17, cell: [1, -3], orientation: 3, theta_deg: 90}
  - {id: 18, cell: [4, 1], orientation: 0, theta_deg: 90}
  - {id: 19, cell: [4, 2], orientation: 0, theta_deg: 90}
  - {id: 20, cell: [5, 2], orientation: 1, theta_deg: 90}
  - {id: 21, cell: [4, 3], orientation: 1, theta_deg: 90}
  - {id: 22, cell: [4, -1], orientation: 2, theta_deg: 90}
  - {id: 23, cell: [4, -2], orientation: 2, theta_deg: 90}
  - {id: 24, cell: [3, -2], orientation: 3, theta_deg: 90}
  - {id: 25, cell: [4, -3], orientation: 3, theta_deg: 90}
connections: lattice
gateways:            # at most 12 modules per radio (docs/protocol.md §6-7)
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2, 3, 4, 5, 6, 7, 8]}
  - {name: gw1, port: /dev/ttyUSB1, baud: 1000000, modules: [9, 10, 11, 12, 13, 14, 15, 16]}
  - {name: gw2, port: /dev/ttyUSB2, baud: 1000000, modules: [17, 18, 19, 20, 21, 22, 23, 24, 25]}
