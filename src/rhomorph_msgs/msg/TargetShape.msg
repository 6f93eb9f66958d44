# A target shape for the planner: the lattice cells the fleet must occupy at θ = 90°.
# Empty `cells_x` means "no target shape" (the goal's `pairs` are executed instead).
uint8 PLACEMENT_EXACT=0      # cells in the root module's lattice frame; the root stays put
uint8 PLACEMENT_TRANSLATE=1  # the shape anywhere (any lattice translation)
uint8 PLACEMENT_RIGID=2      # any translation and quarter-turn rotation
int32[] cells_x              # lattice column of each occupied cell
int32[] cells_y              # lattice row of each occupied cell, one per cells_x entry
uint8 placement
uint16[] pinned_ids          # modules pinned to a cell (the others are interchangeable)
int32[] pinned_x             # the pinned cell of each pinned_ids entry (in the shape's frame)
int32[] pinned_y
