# The default teleoperation graph: the paper's adaptive-predictive ramp (Table 1 values).
# Insertion at 10 mm/s from t = 0.5 s for 3 s, input delay N = 20 samples,
# needle force d = 1 + 100 x1 + 10 x2 (Eq. 36, Figure 8), force reflected from the sensor.
/**:
  ros__parameters:
    sample_period: 0.001
    delay_steps: 20
master_reference:
  ros__parameters:
    trajectory: ramp
    start_time: 0.5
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
    predictor_inputs: control_law
plant_simulator:
  ros__parameters:
    mass: 1.0
    damping: 10.0
    piston_area: 1.0
    integration_step: 1.0e-5
    disturbance:
      offset: 1.0
      stiffness: 100.0
      damping: 10.0
force_reflector:
  ros__parameters:
    source: sensor
    force_scale: 1.0
    cutoff_frequency: 20.0
    force_limit: 5.0
    rate_limit: 500.0
    timeout: 0.05
