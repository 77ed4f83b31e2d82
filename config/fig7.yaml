# Figure 7, the main job: nested SMC (tanh) fed by the observer (45), (50). The observer's gains
# come from the conditions: L1 > 1.64e9 (52), boundary-layer injections tanh(./phi) in (37)-(39)
# (E18), step-by-step gating (E9); W = 4.5e6 > 4.03e6 (50'). The valve is rated 10 mA and the law
# limits its own command to it (anti-windup: plant, observer and controller see one current).
# z3(0) = -10 cm. docs/reproduction.md gives the numbers and the alternatives (fig7_*.yaml).
# Scenario: x3ref = 0.20 m, d = 0.1 m/s, dk_l = 25000 N/m, Te = 20 us (the paper's).
# ROS 2 parameter file: usable with --ros-args --params-file and with `hydro run`.
/**:
  ros__parameters:
    Te: 2.0e-05
    x3_ref: 0.2
    duration: 0.5
    timing: lockstep
    model:
      B: 2200000000.0
      Ps: 30000000.0
      Pr: 100000.0
      m: 20.0
      m0: 50.0
      S: 0.0015
      Vt: 0.0009
      b: 590.0
      kl: 125000.0
      k: 3.62e-05
      alpha: 4.1816e-12
      gamma: 8571.0
hydro_plant:
  ros__parameters:
    dk_l: 25000.0
    disturbance:
      kind: constant
      value: 0.1
    substeps: 1
    u_max: 0.01
    initial_state: [0.0, 0.0, 0.0]
    publish_pressure: false
    publish_truth: true
    ideal_state_sensor: false
hydro_observer:
  ros__parameters:
    L1: 2000000000.0
    L2: 100.0
    L3: 1.0
    initial_state: [0.0, 0.0, -0.1]
    gate_tolerance: 0.001
    output_filter_tau: 0.0
    phi1: 1000000.0
    phi2: 0.1
    phi3: 0.0001
    valve_blend: 0.0002
hydro_controller:
  ros__parameters:
    variant: nested_smc_tanh
    state_source: observer
    u_max: 0.01
    linear_smc:
      lambda: 50.0
      W: 3500000.0
    second_order_smc:
      lambda: 50.0
      h: 100.0
      W1: 50000.0
      W2: 2500.0
    nested_smc:
      W: 4500000.0
      W1: 100.0
      W2: 0.15
      W3: 20.0
    nested_smc_tanh:
      W: 4500000.0
      W1: 100.0
      W2: 0.15
      W3: 20.0
      mu_e: 2000.0
      mu_sigma1: 50.0
      mu_sigma: 0.01
    bounds:
      d_max: 0.1
      dk_max: 25000.0
      x3_max: 0.25
      v_max: 1.0
