# Three modules in an L: 1 at (0,0), 2 east of it, 3 north of 2. With θ2 = 60° and
# θ1 + θ3 = 240° (e.g. 120°/120°) module 1's P2 meets module 3's P3 (geometric latch test).
fleet: {name: l_three, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 0], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 0], orientation: 0, theta_deg: 90}
  - {id: 3, cell: [1, 1], orientation: 0, theta_deg: 90}
connections: lattice
gateways:
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2, 3]}
calibration:
  2: {zero_offset_count: 1000, direction: -1}
  3: {zero_offset_count: 3900, direction: 1}
