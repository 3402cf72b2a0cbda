# The paper's section 5 setting (El Kamel, Beji, Abichou, SyRoCo 2009): six agents
# surround a target C at l = 0.10 m while one obstacle lies across the straight path
# of the middle agents.  The paper reports a clearance above 0.20 m to the obstacle
# (Fig. 4) and every distance to the target converging to 0.10 m (Fig. 5).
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
