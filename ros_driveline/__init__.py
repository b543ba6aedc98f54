"""ros_driveline: the live ROS 2 node around sim_core (``ros2 run ros_driveline driveline_node``).

Modules: ``node`` (the rclpy node and ``main``), ``pacing`` (tick statistics),
``inputs`` (input validation and the lock-step input queue), ``wire`` (the hand-made
CDR of the tick's hot-path messages), ``startup`` (params-file and unknown-parameter
checks), ``diagnostics`` (DiagnosticArray building), ``gcctl`` (the garbage collector
frozen after start-up and run between ticks), ``ticktrace`` (per-tick instrumentation,
``DRIVELINE_TICK_TRACE``) and ``rig`` (the ``driveline rig`` driver commands).
Only ``node``, ``diagnostics`` and ``rig`` import rclpy.
"""
__all__ = ["PACKAGE", "EXECUTABLE"]
PACKAGE = "ros_driveline"
EXECUTABLE = "driveline_node"
