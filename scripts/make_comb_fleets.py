#!/usr/bin/env python3
"""Write the comb fleets of 25, 50 and 100 modules and their goals into the bringup config.

    .venv/bin/python scripts/make_comb_fleets.py      (after `. scripts/env.sh`)

For each size: comb_<n>.yaml (the fleet: spine + teeth, gateways of at most 12 modules) and
comb_<n>_pairs.yaml (every tooth's forward step, then the reverse step of the first half of
the teeth: two rounds of independent steps, the second depending on the first).
"""
from __future__ import annotations

import sys
from pathlib import Path

import yaml
from rhomorph_kinematics.configuration import load_fleet_file

from rhomorph_planner.comb import comb_fleet, gateways, size_for

CONFIG = Path(__file__).resolve().parents[1] / "src" / "rhomorph_bringup" / "config"


def main() -> int:
    for n in (25, 50, 100):
        periods, extra = size_for(n)
        config, teeth = comb_fleet(periods, extra, name=f"comb_{n}")
        fleet = CONFIG / f"comb_{n}.yaml"
        lines = [f"# Comb of {n} modules: a spine along y = 0 with {len(teeth)} teeth (the paper's",
                 "# three-module experiment on a stem, above and below); see rhomorph_planner/comb.py.",
                 "# Written by scripts/make_comb_fleets.py. Every adjacent face latched.",
                 f"fleet: {{name: comb_{n}, root: {config.root}, root_edge: 0, base_frame: rhomorph_base}}",
                 "modules:"]
        for m, spec in config.modules.items():
            lines.append(f"  - {{id: {m}, cell: [{spec.cell[0]}, {spec.cell[1]}], "
                         f"orientation: {spec.orientation}, theta_deg: 90}}")
        lines.append("connections: lattice")
        lines.append("gateways:            # at most 12 modules per radio (docs/protocol.md §6-7)")
        for gw in gateways(list(config.modules)):
            lines.append(f"  - {{name: {gw['name']}, port: {gw['port']}, baud: {gw['baud']}, "
                         f"modules: [{', '.join(str(m) for m in gw['modules'])}]}}")
        fleet.write_text("\n".join(lines) + "\n")
        check = load_fleet_file(fleet)
        assert check.connections == config.connections and check.modules == config.modules
        pairs = [t.forward() for t in teeth] + [t.reverse() for t in teeth[: len(teeth) // 2]]
        doc = {"pairs": [{"connect": p.connect.as_list(), "disconnect": p.disconnect.as_list()}
                         for p in pairs]}
        goal = CONFIG / f"comb_{n}_pairs.yaml"
        goal.write_text(
            f"# {len(teeth)} forward pivots (one per tooth), then {len(teeth) // 2} reverse pivots\n"
            "# (the first teeth back): written by scripts/make_comb_fleets.py.\n"
            + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
        print(f"{fleet.name}: {len(config.modules)} modules, {len(teeth)} teeth, "
              f"{len(gateways(list(config.modules)))} gateways; {goal.name}: {len(pairs)} pairs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
