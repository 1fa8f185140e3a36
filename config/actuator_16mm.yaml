# A worked example in physical units: a 16 mm bore pneumatic cylinder driving a needle
# carriage, adaptive-predictive control (Eq. 36) over the paper's input delay N = 20 samples.
#
# Where the numbers come from (read this before trusting them):
# - piston_area 2.01e-4 m^2: the area of a 16 mm bore, pi (0.016 m)^2 / 4 = 2.011e-4 m^2.
# - pressure 0 .. 6 bar gauge: 0 .. 6.0e5 Pa, a common shop-air supply; the command is the
#   gauge pressure, so the largest thrust is 6.0e5 Pa x 2.01e-4 m^2 = 121 N and the actuator
#   cannot pull (0 Pa is vented; the return comes from the tissue and the offset force).
# - mass 0.5 kg and damping 20 N s/m: NOT taken from a datasheet. No source could be checked
#   from this machine, so no citation is given. They were chosen as plausible for a piston
#   and rod of this bore (tens of grams) plus a needle carriage and driver (a few hundred
#   grams), with viscous seal and guide friction of the order of tens of N s/m. Replace them
#   with your actuator's identified values; the tuning steps in the README stay the same.
# - tissue: the paper's d = 1 + 100 x1 + 10 x2 (for m = 1 kg) scaled by the mass ratio 0.5,
#   so the normalised dynamics per kilogram equal the paper's: d = 0.5 + 50 x1 + 5 x2 (N,
#   the offset including the seal breakaway force and p0 A of the exhaust side).
/**:
  ros__parameters:
    sample_period: 0.001
    delay_steps: 20
master_reference:
  ros__parameters:
    trajectory: step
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
    damping: 20.0
    mass: 0.5
    piston_area: 2.01e-4
    known_disturbance: 0.0
    predictor_inputs: control_law
    pressure_min: 0.0
    pressure_max: 6.0e+5
plant_simulator:
  ros__parameters:
    mass: 0.5
    damping: 20.0
    piston_area: 2.01e-4
    integration_step: 1.0e-5
    disturbance:
      offset: 0.5
      stiffness: 50.0
      damping: 5.0
