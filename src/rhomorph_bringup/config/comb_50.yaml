# Comb of 50 modules: a spine along y = 0 with 8 teeth (the paper's
# three-module experiment on a stem, above and below); see rhomorph_planner/comb.py.
# Written by scripts/make_comb_fleets.py. Every adjacent face latched.
fleet: {name: comb_50, root: 1, root_edge: 0, base_frame: rhomorph_base}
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
  - {id: 10, cell: [9, 0], orientation: 0, theta_deg: 90}
  - {id: 11, cell: [10, 0], orientation: 0, theta_deg: 90}
  - {id: 12, cell: [11, 0], orientation: 0, theta_deg: 90}
  - {id: 13, cell: [12, 0], orientation: 0, theta_deg: 90}
  - {id: 14, cell: [13, 0], orientation: 0, theta_deg: 90}
  - {id: 15, cell: [14, 0], orientation: 0, theta_deg: 90}
  - {id: 16, cell: [15, 0], orientation: 0, theta_deg: 90}
  - {id: 17, cell: [16, 0], orientation: 0, theta_deg: 90}
  - {id: 18, cell: [17, 0], orientation: 0, theta_deg: 90}
  - {id: 19, cell: [1, 1], orientation: 0, theta_deg: 90}
  - {id: 20, cell: [1, 2], orientation: 0, theta_deg: 90}
  - {id: 21, cell: [2, 2], orientation: 1, theta_deg: 90}
  - {id: 22, cell: [1, 3], orientation: 1, theta_deg: 90}
  - {id: 23, cell: [1, -1], orientation: 2, theta_deg: 90}
  - {id: 24, cell: [1, -2], orientation: 2, theta_deg: 90}
  - {id: 25, cell: [0, -2], orientation: 3, theta_deg: 90}
  - {id: 26, cell: [1, -3], orientation: 3, theta_deg: 90}
  - {id: 27, cell: [4, 1], orientation: 0, theta_deg: 90}
  - {id: 28, cell: [4, 2], orientation: 0, theta_deg: 90}
  - {id: 29, cell: [5, 2], orientation: 1, theta_deg: 90}
  - {id: 30, cell: [4, 3], orientation: 1, theta_deg: 90}
  - {id: 31, cell: [4, -1], orientation: 2, theta_deg: 90}
  - {id: 32, cell: [4, -2], orientation: 2, theta_deg: 90}
  - {id: 33, cell: [3, -2], orientation: 3, theta_deg: 90}
  - {id: 34, cell: [4, -3], orientation: 3, theta_deg: 90}
  - {id: 35, cell: [7, 1], orientation: 0, theta_deg: 90}
  - {id: 36, cell: [7, 2], orientation: 0, theta_deg: 90}
  - {id: 37, cell: [8, 2], orientation: 1, theta_deg: 90}
  - {id: 38, cell: [7, 3], orientation: 1, theta_deg: 90}
  - {id: 39, cell: [7, -1], orientation: 2, theta_deg: 90}
  - {id: 40, cell: [7, -2], orientation: 2, theta_deg: 90}
  - {id: 41, cell: [6, -2], orientation: 3, theta_deg: 90}
  - {id: 42, cell: [7, -3], orientation: 3, theta_deg: 90}
  - {id: 43, cell: [10, 1], orientation: 0, theta_deg: 90}
  - {id: 44, cell: [10, 2], orientation: 0, theta_deg: 90}
  - {id: 45, cell: [11, 2], orientation: 1, theta_deg: 90}
  - {id: 46, cell: [10, 3], orientation: 1, theta_deg: 90}
  - {id: 47, cell: [10, -1], orientation: 2, theta_deg: 90}
  - {id: 48, cell: [10, -2], orientation: 2, theta_deg: 90}
  - {id: 49, cell: [9, -2], orientation: 3, theta_deg: 90}
  - {id: 50, cell: [10, -3], orientation: 3, theta_deg: 90}
connections: lattice
gateways:            # at most 12 modules per radio (docs/protocol.md §6-7)
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]}
  - {name: gw1, port: /dev/ttyUSB1, baud: 1000000, modules: [11, 12, 13, 14, 15, 16, 17, 18, 19, 20]}
  - {name: gw2, port: /dev/ttyUSB2, baud: 1000000, modules: [21, 22, 23, 24, 25, 26, 27, 28, 29, 30]}
  - {name: gw3, port: /dev/ttyUSB3, baud: 1000000, modules: [31, 32, 33, 34, 35, 36, 37, 38, 39, 40]}
  - {name: gw4, port: /dev/ttyUSB4, baud: 1000000, modules: [41, 42, 43, 44, 45, 46, 47, 48, 49, 50]}
