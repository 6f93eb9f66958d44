# One module of a fleet configuration.
uint16 id
int32 cell_x                # lattice cell (column) the module occupies at θ = 90°
int32 cell_y                # lattice cell (row)
uint8 orientation           # quarter turns (counterclockwise) of the module's P0 frame in the lattice, 0..3
float64 theta               # folding angle θ [rad]
