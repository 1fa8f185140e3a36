# Robustness case of the adaptive-predictive controller (Eq. 36), ramp: Figure 9.
# Random delay of 1..20 samples each sample; d' = 1 + 200 x1 + 10 x2 + 0.1 sign(sin(pi t)).
# Table 1 of the paper: m = 1 kg, b = 10 N s/m, T = 1 ms, c1 = 25, c2 = 40, c3 = 30 1/s.
/**:
  ros__parameters:
    sample_period: 0.001
    delay_steps: 20
master_reference:
  ros__parameters:
    trajectory: ramp
    start_time: 0.5
    amplitude: 0.01
    velocity: 0.01
    duration: 3.0
    feedforward: true
controller:
  ros__parameters:
    mode: adaptive_predictive
    c1: 25.0
    c2: 40.0
    c3: 30.0
    damping: 10.0
    mass: 1.0
    piston_area: 1.0
    known_disturbance: 0.0
    predictor_inputs: control_law
plant_simulator:
  ros__parameters:
    mass: 1.0
    damping: 10.0
    piston_area: 1.0
    integration_step: 1.0e-5
    delay_mode: random
    delay_min_steps: 1
    seed: 1
    disturbance:
      offset: 1.0
      stiffness: 200.0
      damping: 10.0
      square_amplitude: 0.1
      square_frequency: 0.5
