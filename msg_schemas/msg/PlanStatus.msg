# Outcome of one planning attempt, published for every attempt (accepted or not) on planner/status.
# status takes the Trajectory.STATUS_* values.

std_msgs/Header header
uint64 plan_id
uint8 status
string status_message
bool accepted                    # true when a Trajectory was published for this plan_id
uint32 candidates_sampled
uint32 candidates_refined
float64 time_sampling            # wall seconds
float64 time_ranking
float64 time_refining
float64 time_total               # from the trigger (state arrival or service call) to the outcome
