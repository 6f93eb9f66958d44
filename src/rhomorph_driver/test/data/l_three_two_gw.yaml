# The L of l_three.yaml behind two gateways (one link each, both in one fleet process).
fleet: {name: l_three_two_gw, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 0], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 0], orientation: 0, theta_deg: 90}
  - {id: 3, cell: [1, 1], orientation: 0, theta_deg: 90}
connections: lattice
gateways:
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2]}
  - {name: gw1, port: /dev/ttyUSB1, baud: 1000000, modules: [3]}
calibration:
  2: {zero_offset_count: 1000, direction: -1}
  3: {zero_offset_count: 3900, direction: 1}
