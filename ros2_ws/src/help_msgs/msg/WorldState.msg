# Ground truth of the simulated warehouse. Published on /world/state.

std_msgs/Header header
help_msgs/Auth auth               # signed by the simulator over the whole message
uint32 step                       # simulation step (also on /clock)
string map_name
string[] pallet_ids
help_msgs/GridCell[] pallets      # pallet_ids[i] stands on pallets[i]
help_msgs/RobotState[] robots
