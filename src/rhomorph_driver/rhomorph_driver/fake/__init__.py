"""The fake hardware: simulated radio gateways and modules behind real bytes (pty or TCP).

The driver cannot tell it from a gateway on /dev/ttyUSB0: every test and the demo run the
real serial code path against it. Shipped with the driver, like py_trees_ros' mock/.

- sim: the module (servo, cable, AS5600, magnets, battery) and gateway (radio, framing)
- world: the ground truth (where the modules are, which connectors latch)
- sim_runner: gateways on ptys / sockets, the simulation thread, faults at run time
- fake_hardware: the `fake_hardware` node (parameters in params)
"""
