# One morphpivoting step of Algorithm 1: make `connect`, then release `disconnect`.
Connection connect
Connection disconnect
