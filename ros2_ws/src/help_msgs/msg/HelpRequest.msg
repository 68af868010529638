# A robot asks the whole fleet for help. Broadcast on /help/requests.

std_msgs/Header header            # stamp: when the request was (re)sent
help_msgs/Auth auth               # signer, counter, time and signature (help_common/auth.py)
string request_id                 # unique id, carried by every later message of this exchange
string requester_id               # robot that needs help
uint32 attempt                    # 0 on the first broadcast, +1 on every retry after a failed round
string description                # NL request: scene, location, what is required, why not self
string conflict_id                # detector's id of the conflict behind the request
string conflict_description       # the detector's NL description m_c
help_msgs/GridCell conflict_cell  # x_c
uint32 conflict_duration          # tau_c in steps (0 = until cleared)
string[] required_capabilities    # e.g. ["lift pallets"]
string requester_capabilities     # requester's own capabilities in NL, e.g. "can navigate; cannot lift"
float64 bidding_window            # seconds the requester collects offers before it decides
