"""hydro-rig node runtime: what the plant, observer and controller nodes share (RigNode, declared
parameters, start-up gate, counters, diagnostics, command arbitration, main). The contract
(hydro_msgs_py) stays below it; the node packages build on it and never on each other's nodes."""
