# Parameters of driveline_node (ros2 run ros_driveline driveline_node --ros-args --params-file THIS)
# The node name may carry a namespace: "/**" matches any.
/**:
  ros__parameters:
    vehicle_params_file: ""          # '' = built-in reference vehicle
    # initial_engine_speed_rpm: 800.0  # default: engine.idle_speed_rpm of the vehicle file
    launch_speed_rpm: 2400.0         # launch limiter; 0 = off (rev limit only)
    publish_rate_hz: 1000.0
    pacing: realtime                 # realtime | lockstep
    input_timeout_s: 0.1
    realtime_priority: 50            # SCHED_FIFO 1..99 for the pacing thread (where permitted); 0 = normal
    input_source: ros                # ros | can
    can_interface: virtual
    can_channel: vcan0
    can_dbc: ""                      # '' = packaged DBC
