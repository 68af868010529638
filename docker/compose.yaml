# A small fleet on the aisle_2_blocked scenario: planner, simulator, a mobile picker with its
# conflict detector, and two forklifts, each in its own container (its own process), talking
# over DDS on a shared network.
#   docker compose -f docker/compose.yaml up --build        # Ctrl-C stops every container
#   docker compose -f docker/compose.yaml exec planner ros2 topic echo /help/requests
#   docker compose -f docker/compose.yaml down              # remove the containers and network
# Every service builds (or reuses from the build cache) the local image; none is pulled.
# init + stop_signal: SIGINT reaches each node (through `ros2 run` too: the init process signals
# the whole process group), which then shuts down cleanly within stop_grace_period.
x-node: &node
  image: warehouse-help
  build: {context: .., dockerfile: docker/Dockerfile}
  pull_policy: build
  init: true
  stop_signal: SIGINT
  stop_grace_period: 10s
  environment:
    ROS_DOMAIN_ID: "42"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    TINI_KILL_PROCESS_GROUP: "1"
    PYTHONUNBUFFERED: "1"
  networks: [fleet]

services:
  planner:
    <<: *node
    command: ros2 run stl_planner planner_node --ros-args -r __ns:=/planner
  sim:
    <<: *node
    command: >
      ros2 run warehouse_sim sim_node --ros-args
      --params-file /ws/ros2_ws/src/warehouse_sim/config/sim.yaml
      -p scenario_file:=/ws/ros2_ws/src/warehouse_bringup/scenarios/aisle_2_blocked.yaml
  mobile_1_detector:
    <<: *node
    command: ros2 run warehouse_sim detector_node --ros-args -r __ns:=/mobile_1 -r __node:=conflict_detector
  mobile_1:
    <<: *node
    command: >
      scripts/launch_robot.sh mobile_1 --robot_type mobile_picker
      --capabilities 'can navigate; cannot lift pallets' --start_cell '[7, 0]' --tasks '["F(shelf_d)"]'
  forklift_1:
    <<: *node
    command: scripts/launch_robot.sh forklift_1 --start_cell '[1, 1]' --tasks '["F(dock_west)"]'
  forklift_2:
    <<: *node
    command: scripts/launch_robot.sh forklift_2 --start_cell '[13, 8]' --tasks '["F(dock_east)"]'

networks:
  fleet: {}
