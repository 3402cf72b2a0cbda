# 24 robots from seeded random starts surround a moving target among five obstacles, with
# every term beyond the paper on (README, "Beyond the paper"): ring-gap spacing, the
# inter-robot safety filter with obstacle rows, and the target's velocity fed forward.
# The starts are numpy.random.default_rng(24) draws (test/test_shipped.py draws them
# again): robots 3 to 6 m from the target (radius, angle and heading uniform), control
# points more than 0.5 m from each other and from every obstacle circle, rounded to 1 mm.  The target moves at (0.04, -0.01) m/s; its circle (l = 1 m) passes 0.35 m from
# the obstacle at (2.4, -2.3).  24 robots fit on the circle with D < 2 l sin(pi/24) = 0.26 m.
/**:
  ros__parameters:
    target: [0.0, 0.0]            # C at t = 0 [m]
    circle_radius: 1.0            # l [m]
    obstacles:
      x: [3.5, -3.5, 0.5, -2.0, 2.4]
      y: [3.0, 2.0, -4.0, -3.5, -2.3]
      radius: [0.4, 0.5, 0.4, 0.3, 0.3]
    k_a: 1.0
    k_nu: 1.0
    k_s: 2.0                      # ring-gap spacing gain [1/s]
    control_point_offset: 0.1
    u_max: 0.5
    v_max: 0.5
    w_max: 5.0
    safety:
      enabled: true
      distance: 0.15              # D [m]
      gamma: 1000.0               # [1/(m^4 s)]
      sensing_radius: 1.0         # [m]
      obstacles: true
      obstacle_margin: 0.2        # [m]
    target_motion:
      velocity: [0.04, -0.01]     # C(t) = C(0) + velocity t [m/s]
      feed_forward: true
    control_rate: 50.0
    duration: 60.0
    robots: [robot_00, robot_01, robot_02, robot_03, robot_04, robot_05, robot_06, robot_07, robot_08, robot_09, robot_10, robot_11, robot_12, robot_13, robot_14, robot_15, robot_16, robot_17, robot_18, robot_19, robot_20, robot_21, robot_22, robot_23]
    claims:
      min_clearance: 0.2          # [m]
      radius_tolerance: 0.01      # [m]
      min_separation: 0.15        # = D [m]
      spacing_tolerance: 1.0      # [deg]
simulator:
  ros__parameters:
    simulation_rate: 100.0
    initial_poses:
      robot_00: [3.303, -2.239, 0.47]
      robot_01: [4.156, 1.774, 0.438]
      robot_02: [-4.813, -2.905, 1.524]
      robot_03: [1.286, 5.307, -0.566]
      robot_04: [-5.719, -1.126, 1.903]
      robot_05: [-4.647, -1.228, -1.053]
      robot_06: [0.921, 4.218, -0.808]
      robot_07: [0.676, 3.089, 1.464]
      robot_08: [3.17, -0.699, -0.281]
      robot_09: [4.695, 3.31, -1.21]
      robot_10: [2.519, -5.048, 1.422]
      robot_11: [-0.775, -3.481, -2.226]
      robot_12: [-1.956, -5.1, -1.477]
      robot_13: [-1.176, 3.411, 0.012]
      robot_14: [1.952, -3.413, -2.498]
      robot_15: [0.042, -5.062, 2.197]
      robot_16: [-3.354, 4.422, 0.566]
      robot_17: [3.489, 4.418, -0.989]
      robot_18: [4.958, 1.541, -2.912]
      robot_19: [3.637, -0.071, -1.688]
      robot_20: [0.478, 5.033, 2.968]
      robot_21: [4.069, 3.965, 1.027]
      robot_22: [-3.879, -3.356, -2.614]
      robot_23: [-2.762, 4.943, -0.332]
