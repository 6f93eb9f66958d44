# Three modules in a row at θ = 90°: 1 - 2 - 3 (driver tests).
fleet: {name: three_module, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 0], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 0], orientation: 0, theta_deg: 90}
  - {id: 3, cell: [2, 0], orientation: 0, theta_deg: 90}
connections: lattice
gateways:
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2, 3]}
calibration:
  2: {zero_offset_count: 1000, direction: -1}
  3: {zero_offset_count: 3900, direction: 1}
