# Four modules in a 2 x 2 block (θ = 90°): their four lattice connections close one loop.
fleet: {name: square_four, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 0], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 0], orientation: 0, theta_deg: 90}
  - {id: 3, cell: [0, 1], orientation: 0, theta_deg: 90}
  - {id: 4, cell: [1, 1], orientation: 0, theta_deg: 90}
connections: lattice
