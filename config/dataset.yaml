# Training-set distribution (difftraj_ros.vehicle.distribution.ProblemDistribution): the paper's Table 2.
# Uniform ranges [lo, hi]; degrees and degrees per unit time at this boundary.
# Initial attitude = euler_to_q(yaw 0, pitch, roll); initial z rate 0; other fields as config/problem.yaml.
r_x0: [-2.0, 2.0]
r_y0: [-2.0, 2.0]
r_z0: [1.0, 4.0]
v_x0: [-0.5, -0.2]
v_y0: [-0.5, -0.2]
v_z0: [-1.0, -0.5]
pitch0_deg: [-30.0, 30.0]
roll0_deg: [-30.0, 30.0]
w_x0_deg_s: [-20.0, 20.0]
w_y0_deg_s: [-20.0, 20.0]
landing_x: [-4.0, 4.0]
landing_y: [-4.0, 4.0]
m_wet: [2.0, 5.0]
m_dry: [0.1, 2.0]
gimbal_max_deg: [10.0, 90.0]
T_max: [3.0, 10.0]
T_min: [0.01, 1.0]
objective: time
