# Baseline controller (Eq. 9), ramp at 10 mm/s: Figure 3, Table 2.
# No input delay, no disturbance.
# Table 1 of the paper: m = 1 kg, b = 10 N s/m, T = 1 ms, c1 = 25, c2 = 40, c3 = 30 1/s.
/**:
  ros__parameters:
    sample_period: 0.001
    delay_steps: 0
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
    mode: baseline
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
