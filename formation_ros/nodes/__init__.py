"""ROS 2 plumbing around the pure core: one module per node (``agent``, ``simulator``,
``recorder``, ``replay``) and what they share: :mod:`.interfaces` (topic names, per-role
QoS, message <-> array and stamp conversions), :mod:`.params` (declared parameters ->
validated values), :mod:`.process` (init, spin, clean exit) and :mod:`.executables` (the
light console entry points of ``ros2 run``).  A node module never imports another node
module (a test holds that).  Importing this package imports nothing heavy."""
