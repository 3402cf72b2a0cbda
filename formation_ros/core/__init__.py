"""The pure core: the law, the unicycle, the parameter schema, scenarios, the headless
simulation, metrics and the lock-step bookkeeping.  numpy (and PyYAML for files) only:
nothing here imports rclpy or a ROS message package (a test holds that)."""
