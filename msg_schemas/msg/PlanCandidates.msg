# Every diffusion candidate of one plan, in sampling order, with the rank the planner gave it.

std_msgs/Header header
uint64 plan_id
Trajectory[] candidates          # status STATUS_CANDIDATE; landing_risk filled, SCvx fields zero
float64[] scores                 # ranking score, lower is better
int32 selected                   # index of the candidate the published plan was refined from, -1 if none
