# A planned landing trajectory: K nodes uniformly spaced in time over [0, t_f], first-order-hold thrust.
# Same units and frames as LanderState; thrusts are in the body frame.

# Plan status (also used by PlanStatus.status).
uint8 STATUS_OK = 0              # refined from a diffusion candidate; converged and propagation-checked
uint8 STATUS_OK_COLD_START = 1   # every candidate failed; a cold-start SCvx solve succeeded
uint8 STATUS_CANDIDATE = 2       # an unrefined diffusion sample (only inside PlanCandidates)
uint8 STATUS_FAILED = 10         # no candidate and no cold start gave a feasible plan
uint8 STATUS_TIMEOUT = 11        # the deadline passed before any plan was accepted
uint8 STATUS_INVALID_INPUT = 12  # the lander state or risk map was rejected (see status_message)
uint8 STATUS_STALE_INPUT = 13    # an input is older than its staleness limit
uint8 STATUS_NO_INPUT = 14       # a lander state or risk map has not been received yet
uint8 STATUS_CANCELED = 15       # the caller canceled the plan (action planner/plan_landing)

std_msgs/Header header           # stamp: when the plan was published; frame as LanderState
uint64 plan_id                   # increases by one per planning attempt of a node
builtin_interfaces/Time input_stamp   # header stamp of the lander state the plan starts from

float64[] time_from_start                  # per node, seconds in non-dimensional time
geometry_msgs/Point[] positions
geometry_msgs/Vector3[] velocities
geometry_msgs/Quaternion[] orientations
geometry_msgs/Vector3[] angular_velocities
float64[] masses
geometry_msgs/Vector3[] thrusts            # body frame

geometry_msgs/Point landing_site
float64 t_f
float64 fuel                     # m(0) - m(t_f)

# Quality record
uint8 status
string status_message
uint32 scvx_iterations
float64 virtual_control_norm     # final max |nu| of the SCvx solve (0 for candidates)
float64 propagation_error        # max-norm miss of the nonlinear propagation at touchdown (position, velocity)
float64 landing_risk             # risk-map value at the landing site, 0..1
uint32 candidates_sampled
float64 time_sampling            # wall seconds
float64 time_ranking
float64 time_refining
