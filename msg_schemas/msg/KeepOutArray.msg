# The keep-out volumes perception reports (topic /landing/keep_outs), replacing the previous set.
# header.frame_id must be the planner's frame (parameter `frame_id`, default "map"); an empty list means none.
# The planner refuses the whole message (and keeps the last valid one) if a value is not finite, a semi-axis
# is not positive, or it holds more than the parameter `max_keep_outs` volumes.

std_msgs/Header header
KeepOut[] volumes
