# A conflict that blocks a robot, as reported by a conflict detector (the paper's VLM step).
# Published on /<robot>/conflicts.

std_msgs/Header header            # stamp: time of the camera frame; frame_id: camera frame
help_msgs/Auth auth               # signer, counter, time and signature (help_common/auth.py)
string conflict_id                # unique per detected conflict, stable while it persists
string robot_id                   # robot whose camera saw it
string description                # natural-language description m_c of the scene
string object_type                # what blocks the way, e.g. "pallet"; "" when unknown
help_msgs/GridCell cell           # blocked grid cell x_c
uint32 duration                   # expected duration tau_c in steps; 0 = until someone clears it
float32 blocked_fraction          # share of the aisle width the object covers, 0..1
float32 confidence                # detector confidence, 0..1
string detector                   # backend that produced the report: "opencv", "vlm:<model>"
