# A robot's answer to a help request: an offer priced by its own STL/MILP plans, or a decline.
# Sent to the requester on /<requester>/help/offers.

uint8 PLAN_NONE=0                 # no plan was computed (declined before planning)
uint8 PLAN_OPTIMAL=1
uint8 PLAN_INFEASIBLE=2
uint8 PLAN_TIMEOUT=3
uint8 PLAN_ERROR=4

std_msgs/Header header
help_msgs/Auth auth               # signer, counter, time and signature (help_common/auth.py)
string request_id
string helper_id
uint32 attempt                    # the request attempt this answers (HelpRequest.attempt)
bool can_help                     # false: this is a decline, see decline_reason
string offer_text                 # NL offer: capabilities used, location, what it will do
string[] capabilities_used
help_msgs/GridCell helper_cell    # helper's cell when it planned
uint32 distance_to_conflict       # shortest-path steps from helper_cell to x_c
string help_stl                   # STL help task phi_help the helper planned for
help_msgs/Region[] help_regions   # regions phi_help names that are not on the map (help/drop site)
string stl_source                 # "llm", "template", or "template-fallback" when the LLM's STL failed validation
int32 tau_help                    # steps until the help task is done (requester waits this long)
int32 tau_new                     # extra steps the helper's own tasks are delayed
int32 orig_makespan               # T(phi_orig; X_orig)
int32 new_makespan                # T(phi_new; X_new)
float64 solve_seconds             # planner time for both plans
uint8 plan_status                 # PLAN_* constant
string decline_reason             # why it cannot help ("" when can_help)
help_msgs/GridCell[] plan         # the updated path X_new, t = 0..new_makespan
