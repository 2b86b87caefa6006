# The free-site dataset's distribution (difftraj dataset --free-site --distribution config/dataset_free_site.yaml):
# Table 2's start states (position, velocity, attitude, rates; the site is free) with the planner's vehicle
# (config/planner.yaml: m_dry 2.2, T_min 0.3, T_max 5.0, gimbal 20 deg) and wet masses it can land
# (thrust-to-weight 5 / 4.0 = 1.25 at the heaviest). Degrees and degrees per unit time at this boundary.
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
m_wet: [2.6, 4.0]
m_dry: [2.2, 2.2]
gimbal_max_deg: [20.0, 20.0]
T_max: [5.0, 5.0]
T_min: [0.3, 0.3]
objective: time
