# Nav2's docking server (nav2_docking / opennav_docking) docking on dockd's pose, published by
# dockd-ros2 on `detected_dock_pose` (see docs/ros2.md). Merge into your Nav2 parameter file.
# One edit is required: each dock's `pose` in your map (below, marked EDIT BEFORE USE).
# Only the keys that concern dockd are commented; the controller's gains are Nav2's defaults.
docking_server:
  ros__parameters:
    controller_frequency: 50.0
    initial_perception_timeout: 5.0
    wait_charge_timeout: 5.0
    dock_approach_timeout: 30.0
    undock_linear_tolerance: 0.05
    undock_angular_tolerance: 0.1
    max_retries: 3
    # dockd's docking pose is in base_link: the frame dockd-ros2 stamps (--frame-id).
    base_frame: "base_link"
    fixed_frame: "odom"
    dock_backwards: false
    dock_prestaging_tolerance: 0.5

    dock_plugins: ["dockd_dock"]
    dockd_dock:
      # SimpleNonChargingDock for stations without charging contacts.
      plugin: "opennav_docking::SimpleChargingDock"
      # Dock on detected_dock_pose (geometry_msgs/msg/PoseStamped, reliable, volatile, keep
      # last 10), which dockd-ros2 publishes for every scan that shows the station.
      use_external_detection_pose: true
      # dockd's scans come at ~33 Hz; a detection older than 1 s means the station left view.
      external_detection_timeout: 1.0
      # dockd's pose is already the docking pose (where base_link must be when docked, x
      # along the docking direction): no offset, no rotation.
      external_detection_translation_x: 0.0
      external_detection_translation_y: 0.0
      external_detection_rotation_roll: 0.0
      external_detection_rotation_pitch: 0.0
      external_detection_rotation_yaw: 0.0
      # dockd filters with the station's filter_window (--pose dock_filtered); with the raw
      # pose (--pose dock, the default) let Nav2's own filter smooth it.
      filter_coef: 0.1
      docking_threshold: 0.02
      staging_x_offset: -0.7
      staging_yaw_offset: 0.0
      use_battery_status: false
      use_stall_detection: false

    # The docks, in the map: their poses only guide the approach to the staging pose; the
    # final approach uses dockd's detection.
    docks: ["station_AS1"]
    station_AS1:
      type: "dockd_dock"
      frame: map
      # !!! EDIT BEFORE USE: the station's pose in YOUR map, [x, y, yaw] in m, m, rad (e.g. from
      # RViz's "Publish Point" on the station, or `ros2 run tf2_ros tf2_echo map base_link`
      # with the vehicle docked). There is no default: until this line is uncommented and set,
      # the docking server refuses the dock ("has no pose") instead of sending the robot to
      # stage at the map's origin.
      # pose: [X, Y, YAW]

    controller:
      k_phi: 3.0
      k_delta: 2.0
      v_linear_min: 0.05
      v_linear_max: 0.15
