"""The live view: the rig's topics served to Foxglove over its WebSocket protocol while it runs
(``hydro run --live``, ``hydro live``), decimated, off the control path; docs/foxglove/README.md.
"""
