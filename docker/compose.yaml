# A small fleet on the aisle_2_blocked scenario: planner, simulator, a mobile picker with its
# conflict detector, and two forklifts, each in its own container (its own process), talking
# over DDS on a shared network.
#   docker compose -f docker/compose.yaml up --build        # Ctrl-C stops every container
#   docker compose -f docker/compose.yaml exec planner ros2 topic echo /help/requests
#   docker compose -f docker/compose.yaml down              # remove the containers and network
# Every service builds (or reuses from the build cache) the local image; none is pulled.
# Security (README, "Security"): the one-shot `keys` service creates, in the `keys` volume, an
# SROS2 keystore with one enclave per node (DDS Security: authentication, access control and
# encryption by the DDS layer, ROS_SECURITY_STRATEGY=Enforce) and the fleet keystore of the
# application-level signatures (HELP_AUTH_MODE). NOT TESTED: no Docker engine and no DDS
# Security build on the development machine (the PyPI Fast DDS has none).
# init + stop_signal: SIGINT reaches each node (through `ros2 run` too: the init process signals
# the whole process group), which then shuts down cleanly within stop_grace_period.
x-node: &node
  image: warehouse-help
  build: {context: .., dockerfile: docker/Dockerfile}
  pull_policy: build
  init: true
  stop_signal: SIGINT
  stop_grace_period: 10s
  environment: &env
    ROS_DOMAIN_ID: "7"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    TINI_KILL_PROCESS_GROUP: "1"
    PYTHONUNBUFFERED: "1"
    ROS_SECURITY_KEYSTORE: /keys/sros2
    ROS_SECURITY_ENABLE: "true"
    ROS_SECURITY_STRATEGY: Enforce
    HELP_KEYSTORE: /keys/fleet
    # enforce once help_agent.robot_node signs (README, Security); warn checks and logs only
    HELP_AUTH_MODE: ${HELP_AUTH_MODE:-warn}
  volumes: [keys:/keys]
  depends_on:
    keys: {condition: service_completed_successfully}
  networks: [fleet]

services:
  keys:
    image: warehouse-help
    build: {context: .., dockerfile: docker/Dockerfile}
    pull_policy: build
    volumes: [keys:/keys]
    environment: {ROS_SECURITY_KEYSTORE: /keys/sros2}
    command:
      - bash
      - -c
      - |
        set -e
        [ -d /keys/sros2 ] || ros2 security create_keystore /keys/sros2
        for enclave in planner warehouse_sim mobile_1/conflict_detector mobile_1/help_agent \
                       forklift_1/help_agent forklift_2/help_agent; do
          [ -d "/keys/sros2/enclaves/warehouse/$$enclave" ] ||
            ros2 security create_enclave /keys/sros2 "/warehouse/$$enclave"
        done
        python -m help_common.keystore create --keystore /keys/fleet --ids planner \
          warehouse_sim operator mobile_1 mobile_1.detector forklift_1 forklift_1.detector \
          forklift_2 forklift_2.detector
  planner:
    <<: *node
    command: >
      ros2 run stl_planner planner_node --ros-args -r __ns:=/planner
      --enclave /warehouse/planner
  sim:
    <<: *node
    command: >
      ros2 run warehouse_sim sim_node --ros-args --enclave /warehouse/warehouse_sim
      --params-file /ws/ros2_ws/src/warehouse_sim/config/sim.yaml
      -p scenario_file:=/ws/ros2_ws/src/warehouse_bringup/scenarios/aisle_2_blocked.yaml
  mobile_1_detector:
    <<: *node
    command: >
      ros2 run warehouse_sim detector_node --ros-args -r __ns:=/mobile_1
      -r __node:=conflict_detector --enclave /warehouse/mobile_1/conflict_detector
  mobile_1:
    <<: *node
    environment: {<<: *env, ROS_SECURITY_ENCLAVE_OVERRIDE: /warehouse/mobile_1/help_agent}
    command: >
      scripts/launch_robot.sh mobile_1 --robot_type mobile_picker
      --capabilities 'can navigate; cannot lift pallets' --start_cell '[7, 0]' --tasks '["F(shelf_d)"]'
  forklift_1:
    <<: *node
    environment: {<<: *env, ROS_SECURITY_ENCLAVE_OVERRIDE: /warehouse/forklift_1/help_agent}
    command: scripts/launch_robot.sh forklift_1 --start_cell '[1, 1]' --tasks '["F(dock_west)"]'
  forklift_2:
    <<: *node
    environment: {<<: *env, ROS_SECURITY_ENCLAVE_OVERRIDE: /warehouse/forklift_2/help_agent}
    command: scripts/launch_robot.sh forklift_2 --start_cell '[13, 8]' --tasks '["F(dock_east)"]'

networks:
  fleet: {}
volumes:
  keys: {}
