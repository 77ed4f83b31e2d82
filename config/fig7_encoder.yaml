# Figure 7 on a realistic encoder: 1 um RMS noise and 1 um quantization on the measured position
# (faults.noise_std, faults.quantization). The paper's design (45), (50) with the freedoms it
# leaves: wider observer layers (phi2 = 1 m/s, phi3 = 3 mm), a 0.3 ms low-pass of the z3
# injection in the estimate (output_filter_tau) and gentler slopes of sigma_1 (mu_e = 100 /m,
# mu_sigma1 = 5 s/m). docs/reproduction.md, "On a realistic encoder", gives the figures and the
# cost (settling, the clean-sensor rest error). Otherwise as fig7.yaml.
# Scenario: x3ref = 0.20 m, d = 0.1 m/s, dk_l = 25000 N/m, Te = 20 us (the paper's).
# ROS 2 parameter file: usable with --ros-args --params-file and with `hydro run`.
/**:
  ros__parameters:
    Te: 2.0e-05
    x3_ref: 0.2
    duration: 1.5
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
    faults:
      seed: 0
      noise_std: 1.0e-06
      quantization: 1.0e-06
hydro_observer:
  ros__parameters:
    L1: 2000000000.0
    L2: 100.0
    L3: 1.0
    initial_state: [0.0, 0.0, -0.1]
    gate_tolerance: 0.001
    output_filter_tau: 0.0003
    phi1: 1000000.0
    phi2: 1.0
    phi3: 0.003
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
      mu_e: 100.0
      mu_sigma1: 5.0
      mu_sigma: 0.01
    bounds:
      d_max: 0.1
      dk_max: 25000.0
      x3_max: 0.25
      v_max: 1.0
