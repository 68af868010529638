# What a robot is and does. Published on /<robot>/state (transient local).

std_msgs/Header header
help_msgs/Auth auth               # signer, counter, time and signature (help_common/auth.py)
string robot_id
string robot_type                 # e.g. "forklift", "mobile_picker"
string capabilities               # NL capabilities, e.g. "can navigate; can lift pallets"
help_msgs/GridCell cell
bool busy                         # committed to a help task
bool carrying                     # holds a pallet
string status                     # "idle", "executing", "blocked", "helping", "offline"
string current_request_id         # help being executed ("" if none)
string[] task_specs               # the robot's own tasks as STL
help_msgs/GridCell[] plan         # current plan, t = 0..len-1, from the step it was adopted
uint32 plan_step                  # index into plan of the current cell
uint32[] pick_steps               # plan indices where the robot lifts the pallet in its cell
uint32[] place_steps              # plan indices where the robot sets down what it carries
uint32 plan_revision              # +1 every time the robot adopts a new plan (the sim restarts it then)
