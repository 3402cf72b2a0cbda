# The paper's section 5 setting (config/paper.yaml) with the terms beyond the paper on
# (README, "Beyond the paper"): the ring-gap spacing term spreads the six robots evenly
# on the circle (the paper's law leaves them in two clusters of three, 3 mm apart), and
# the inter-robot safety filter keeps every pair of control points at least D = 0.05 m
# apart on the way (six robots fit on the circle with D < 2 l sin(pi/6) = 0.10 m).  The
# filter's obstacle rows keep the clearance above the paper's 0.20 m: without them the
# inter-robot rows push robots towards the obstacle (clearance 0.13 m).
/**:
  ros__parameters:
    target: [0.0, 0.0]            # C [m]
    circle_radius: 0.1            # l [m]
    obstacles:                    # one obstacle circle, centre O and radius r [m]
      x: [1.2]
      y: [0.0]
      radius: [0.2]
    k_a: 20.0                     # attractive gain [1/(m^2 s)]
    k_nu: 5.0                     # regulator gain
    k_s: 1.0                      # ring-gap spacing gain [1/s]
    safety:                       # inter-robot safety filter (control barrier function)
      enabled: true
      distance: 0.05              # D between control points [m]
      gamma: 10000.0              # barrier gain [1/(m^4 s)]
      sensing_radius: 0.3         # robots farther than this give no row [m]
      obstacles: true             # obstacle rows too ...
      obstacle_margin: 0.25       # ... keeping the control point 0.25 m beyond each circle [m]
    control_point_offset: 0.05    # d [m]
    u_max: 1.0                    # |u| limit [m/s]
    v_max: 1.0                    # |v| limit [m/s]
    w_max: 20.0                   # |w| limit [rad/s]
    control_rate: 50.0            # [Hz]
    duration: 25.0                # [s]
    robots: [robot_0, robot_1, robot_2, robot_3, robot_4, robot_5]
    claims:
      min_clearance: 0.2          # the paper's Fig. 4 bound [m]
      radius_tolerance: 0.001     # converged within 1 mm [m]
      min_separation: 0.05        # every pair at least D apart [m]
      spacing_tolerance: 1.0      # every final gap within 1 deg of 60 deg [deg]
simulator:
  ros__parameters:
    simulation_rate: 200.0        # [Hz]
    initial_poses:                # [x m, y m, theta rad]
      robot_0: [3.0, -1.0, 3.14159]
      robot_1: [3.0, -0.6, 3.14159]
      robot_2: [3.0, -0.2, 3.14159]
      robot_3: [3.0, 0.2, 3.14159]
      robot_4: [3.0, 0.6, 3.14159]
      robot_5: [3.0, 1.0, 3.14159]
