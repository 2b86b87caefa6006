# Problem defaults (difftraj_ros.vehicle.problem.Problem): the paper's Table 1 and Szmuk & Acikmese 2018.
# test/test_config_files.py keeps this file equal to the defaults.
# Non-dimensional units; inertial frame z up (REP-103); quaternions [w, x, y, z]; angles in degrees.
r0: [2.0, 2.0, 4.0]            # initial position
v0: [-0.5, -0.5, -1.0]         # initial velocity
q0: [1.0, 0.0, 0.0, 0.0]       # initial attitude (body in inertial); null = free
w0: [0.0, 0.0, 0.0]            # initial body rate, rad per unit time
m_wet: 3.0                     # initial (wet) mass
m_dry: 2.2                     # dry mass, m >= m_dry
T_min: 0.3                     # thrust magnitude lower bound
T_max: 5.0                     # thrust magnitude upper bound
gimbal_max_deg: 20.0           # max angle between thrust and body z
landing_site: [0.0, 0.0]       # (x, y) of the landing point; null = free within landing_box
landing_box: [-4.0, 4.0, -4.0, 4.0]   # x_min, x_max, y_min, y_max for a free landing site
glideslope_deg: null           # tan(gs) |r_xy - site| <= r_z; null = off (Szmuk: 20)
objective: time                # time | fuel
K: 20                          # discretization nodes (Table 1)
t_f_guess: 3.0                 # flight time guess (Table 1)
v_f: [0.0, 0.0, -0.1]          # final velocity
q_f: [1.0, 0.0, 0.0, 0.0]      # final attitude (upright)
tilt_max_deg: 90.0             # max tilt of body z from inertial z
w_max_deg_s: 60.0              # max body rate norm, deg per unit time
J: [0.01, 0.01, 0.01]          # diagonal inertia (Table 1)
r_T: [0.0, 0.0, -0.01]         # thrust point in body frame (Table 1)
alpha_m: 0.01                  # fuel consumption rate (Table 1)
g: [0.0, 0.0, -1.0]            # gravity (Table 1)
