# Demo fleet (scripts/launch_fleet.sh ros2_ws/src/warehouse_bringup/config/fleet_demo.yaml):
# mobile_1, a picker that cannot lift, drives down aisle 2 towards shelf_d, but a pallet stands
# in the aisle at (7, 4). Its conflict detector sees the pallet, mobile_1 asks the fleet for
# help, the three forklifts price offers with their own STL/MILP plans and mobile_2 (another
# picker) declines. The cheapest forklift carries the pallet away and mobile_1 drives on.
domain: 7                         # ROS_DOMAIN_ID of this fleet (1-9 are for fleet files; README, Security)
# auth: enforce                   # enforce | warn | off; unset = enforce (warn while the robot
                                  # nodes do not sign yet); keys: scripts/fleet_keys.sh this file
planner:
  enabled: true
  parameters: {}
simulator:
  enabled: auto                   # started when warehouse_sim.sim_node is importable
  parameters:
    step_period: 0.5
  scenario:                       # the simulator's scenario; its robots are the fleet's
    name: fleet_demo
    pallets:
      - {id: blocker, cell: [7, 4]}
per_robot_nodes:
  - module: warehouse_sim.detector_node
    name: conflict_detector
    enabled: auto
    parameters: {backend: opencv}
defaults:
  strategy: optimal
  llm_backend: template           # llm: grammar-constrained Gemma 3 270M (slower)
  bidding_window: 5.0
  horizon: 40
robots:
  - id: mobile_1
    robot_type: mobile_picker
    capabilities: "can navigate; cannot lift pallets"
    start_cell: [7, 0]
    tasks: ["F(shelf_d)"]
  - id: mobile_2
    robot_type: mobile_picker
    capabilities: "can navigate; cannot lift pallets"
    start_cell: [1, 0]
    tasks: ["F(shelf_a)"]
  - id: forklift_1
    robot_type: forklift
    capabilities: "can navigate; can lift pallets"
    start_cell: [0, 8]
    tasks: ["F(staging_west)"]
  - id: forklift_2
    robot_type: forklift
    capabilities: "can navigate; can lift pallets"
    start_cell: [14, 1]
    tasks: ["F(dock_east)"]
  - id: forklift_3
    robot_type: forklift
    capabilities: "can navigate; can lift pallets"
    start_cell: [12, 9]
    tasks: ["F(staging_east)"]
