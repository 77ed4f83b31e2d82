"""The composed rig: plant, observer and controller in one compiled loop, recorded in-process."""
