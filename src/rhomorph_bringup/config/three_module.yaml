# Paper experiment (a): three modules, one morphpivoting (Sec. V-A, Fig. "three prototypes").
# M1 at the corner, M2 east of it, M3 north of it; all θ = 90°. The three meet at the
# lattice point (1, 1), where each module's θ vertex lies (M1 orientation 0: V2 = NE;
# M2, M3 orientation 1: V2 = NW / V0 = SE), so the morph IK opens all three to 120°
# (3 × 120° = 360° closes the gap), M2.P1 meets M3.P0, M1–M3 releases, θ back to 90°:
# M3 has pivoted about (1, 1) from cell (0, 1) to cell (1, 1).
fleet: {name: three_module, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 0], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 0], orientation: 1, theta_deg: 90}
  - {id: 3, cell: [0, 1], orientation: 1, theta_deg: 90}
connections: lattice          # M1.P1–M2.P2 and M1.P2–M3.P3
gateways:
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2, 3]}
