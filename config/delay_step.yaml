# The true delay steps from 20 to 40 samples at t = 1.5 s; the controller follows it
# (README, "Delay estimation"). Paper's ramp (10 mm/s), Table 1 gains, d = 1 + 100 x1 + 10 x2,
# Karafyllis-Krstic predictor inputs (the issued commands in flight).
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
    preview_steps: 50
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
    predictor_inputs: issued
    delay_adaptation: follow
    delay_source: force
    delay_min: 5
    delay_max: 50
plant_simulator:
  ros__parameters:
    mass: 1.0
    damping: 10.0
    piston_area: 1.0
    integration_step: 1.0e-5
    delay_schedule: [1.5, 40.0]
    disturbance:
      offset: 1.0
      stiffness: 100.0
      damping: 10.0
