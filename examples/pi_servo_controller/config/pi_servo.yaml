# pi_servo_controller's parameters, for --params-file after the rig's scenario file (which
# gives '/**': Te, timing, x3_ref). Gains tuned on config/fig7.yaml's plant (docs/controllers.md).
pi_servo_controller:
  ros__parameters:
    kp: 0.4       # A/m
    ki: 20.0      # A/(m s)
    kv: 0.006     # A s/m, on the observer's z~2
    u_max: 0.01   # A, the valve's rating (fig7's u_max)
