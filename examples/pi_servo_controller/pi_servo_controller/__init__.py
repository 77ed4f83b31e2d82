"""pi_servo_controller: an example controller for hydro-rig, written against docs/controllers.md.

law.py holds the pure law (also the composed rig's plugin ``pi_servo``), node.py the managed
node ``pi_servo_controller_node``.
"""
