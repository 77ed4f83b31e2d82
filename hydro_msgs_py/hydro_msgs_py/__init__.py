"""hydro-rig contract: topic names, QoS, units, core/message conversion, bag schema."""
