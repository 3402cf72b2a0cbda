# Four TurtleBot3-Burger-class robots (0.22 m/s, 2.84 rad/s) surround a target at
# 1 m while avoiding a 0.3 m obstacle.  The obstacle radius is inflated by the robot
# body radius (0.105 m) and |d| (0.1 m): the control point keeps 0.5 m from O.
/**:
  ros__parameters:
    target: [0.0, 0.0]            # C [m]
    circle_radius: 1.0            # l [m]
    obstacles:
      x: [3.0]
      y: [0.2]
      radius: [0.505]             # 0.3 m obstacle + 0.105 m body + 0.1 m control-point offset
    k_a: 0.5
    k_nu: 0.1
    control_point_offset: 0.1     # d [m]
    u_max: 0.22                   # [m/s]
    v_max: 0.22                   # TurtleBot3 Burger max linear speed [m/s]
    w_max: 2.84                   # TurtleBot3 Burger max angular speed [rad/s]
    control_rate: 20.0            # [Hz]
    odom_timeout: 0.5             # [s]
    duration: 40.0                # [s]
    robots: [tb3_0, tb3_1, tb3_2, tb3_3]
    claims:
      min_clearance: 0.1          # margin beyond the inflated radius [m]
      radius_tolerance: 0.01      # converged within 1 cm [m]
simulator:
  ros__parameters:
    simulation_rate: 100.0        # [Hz]
    cmd_timeout: 0.5              # [s]
    initial_poses:                # [x m, y m, theta rad]
      tb3_0: [6.0, -1.5, 3.14159]
      tb3_1: [6.0, -0.5, 3.14159]
      tb3_2: [6.0, 0.5, 3.14159]
      tb3_3: [6.0, 1.5, 3.14159]
