# Parameters of a conflict_detector node (one per robot, started in the robot's namespace).
# The "/**" wildcard applies them to every detector whatever its namespace.
/**/conflict_detector:
  ros__parameters:
    robot_id: ""              # "" = the node's namespace
    backend: opencv           # opencv | vlm
    model_dir: ""             # vlm: a local image-text-to-text model directory
    vlm_device: cpu
    vlm_max_new_tokens: 64
    report_robots: false      # also report robots standing in the way (duration 5 steps)
    min_confidence: 0.3
    clear_frames: 2           # frames without the blockage before it counts as cleared
    confirm_frames: 1         # frames a new blockage must be seen before it is reported
    republish_every: 4        # re-report a persisting blockage every N frames (0 = once)
    check_without_plan: false # true: an idle robot (no plan ahead) also checks straight ahead
    camera:                   # must match the simulator's camera mounting
      mount_height: 1.4
      mount_back: 0.3
      pitch_deg: 28.0
      max_range: 6
