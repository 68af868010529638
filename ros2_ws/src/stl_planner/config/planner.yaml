# Parameters of the stl_planner node (run it in the /planner namespace):
#   python -m stl_planner.planner_node --ros-args --params-file config/planner.yaml
#
# Admission (stl_planner/solver_pool.py): each request names its client (PlanPath client_id;
# in auth mode enforce it must be the request's verified signer, else the request is refused).
# At most max_per_client solves of one client run at once and max_queue_per_client more may
# wait; a request beyond that is refused at once ("request refused: ..."). Free solvers go to
# the waiting clients round-robin, so one client's flood or long solves cannot starve another
# client. max_time_limit bounds the solver time one request may ask for (robots ask for 20 s).
# auth_mode / keystore default to $HELP_AUTH_MODE / $HELP_KEYSTORE: the planner then signs every
# answer as "planner" (robots in enforce mode refuse any other answer).
/**:
  ros__parameters:
    map_file: ""             # map YAML for requests without map_yaml; "" = shipped warehouse_15x10
    default_horizon: 50      # H used when a request says horizon = 0
    default_time_limit: 10.0 # seconds used when a request says time_limit = 0
    max_workers: 2           # solver processes = concurrent solves (read only)
    max_time_limit: 30.0     # largest time_limit of one request, s (read only)
    max_per_client: 1        # concurrent solves of one client_id (read only)
    max_queue_per_client: 4  # waiting requests of one client_id; more are refused (read only)
