# Percutaneous needle insertion through layered tissue (skin, fat, muscle, liver), with the
# layered needle model of pneu_teleop.core.disturbance: elastic loading of each layer's
# surface up to its puncture force, then cutting at the tip and friction along the shaft.
# The needle goes in at 10 mm/s to 25 mm, holds, and comes back out to 5 mm (waypoints).
# Values are of the order reported for percutaneous insertion (puncture forces of 0.5 to
# 2 N, friction of a few tens of N per metre of shaft; van Gerwen et al. 2012).
/**:
  ros__parameters:
    sample_period: 0.001
    delay_steps: 20
master_reference:
  ros__parameters:
    trajectory: waypoints
    start_time: 0.5
    waypoint_times: [2.5, 3.0, 4.5]
    waypoint_positions: [0.025, 0.025, 0.005]
    duration: 5.5
controller:
  ros__parameters:
    mode: adaptive_predictive
    c1: 15.0
    c2: 40.0
    c3: 10.0
    predictor_inputs: issued
plant_simulator:
  ros__parameters:
    disturbance:
      offset: 1.0
      #                      skin    fat     muscle  liver
      layer_depths:         [0.002,  0.006,  0.012,  0.018]
      layer_stiffness:      [500.0,  150.0,  300.0,  250.0]
      layer_puncture_force: [1.2,    0.2,    0.8,    0.6]
      layer_cutting_force:  [0.3,    0.1,    0.4,    0.3]
      layer_friction:       [20.0,   10.0,   30.0,   25.0]
      layer_viscous_friction: [200.0, 100.0, 300.0,  250.0]
      friction_velocity: 0.001
