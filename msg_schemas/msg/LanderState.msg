# State of the lander, non-dimensional units of the paper's Table 1 (gravity magnitude 1).
# Inertial frame per REP-103 (z up), origin at the centre of the landing area; header.frame_id
# names it (the planner's `frame_id` parameter, default "map").

std_msgs/Header header
geometry_msgs/Point position            # r_I
geometry_msgs/Vector3 velocity          # v_I
geometry_msgs/Quaternion orientation    # body attitude in the inertial frame (Hamilton, unit norm)
geometry_msgs/Vector3 angular_velocity  # omega_B, body frame, rad per unit time
float64 mass                            # m
