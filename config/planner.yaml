# Parameters of the planner node (ROS 2 parameter file):
#   planner --ros-args --params-file config/planner.yaml
# The node's built-in defaults are these values (test/ros/test_parameters.py checks that).
# Each is declared once, with its description and range, in its dataclass (`planner --help` and
# docs/planner_node.md list them); a value outside its range is refused.
# Units: non-dimensional (Table 1), angles in degrees at this boundary.
planner:
  ros__parameters:
    model_path: ""              # '' = the bundled planner model (models/planner.pt); with composition.mcmc.kind
                                # ula/mala/hmc the energy teacher (models/default.pt)
    replan_rate_hz: 1.0         # plans per second while both inputs are fresh; 0 = only on the planner/plan service
    state_timeout_s: 1.0        # lander state older than this (header stamp vs node clock) is stale; 0 = never
    risk_map_timeout_s: 0.0     # same for the risk map; 0 = never (maps are latched)
    mcap_dir: log/difftraj      # one MCAP file per run here; '' = no log
    log_candidates: true        # also log every candidate (~190 of the ~205 KiB per plan)
    frame_id: map               # inertial frame (REP-103, z up) expected on inputs and used on outputs
    torch_threads: 1            # torch intra-op threads for sampling (2: -25 % sampling on a quiet machine,
                                # but up to 5 s per step on a loaded one: the deadline and cancel need 1)
    unknown_risk: 1.0           # risk of unmapped terrain (off the map, OccupancyGrid -1); off-map sites are never used
    autostart: true             # configure and activate at startup; false: wait for planner/change_state
    log_split_size_mib: 512.0   # new log file before one passes this size (MiB; 0 = never). 1 Hz replanning writes
                                # ~0.7 GiB/h with log_candidates, ~30 MB/h without
    log_split_duration_s: 3600.0  # new log file when one spans this long (node clock s; 0 = never)
    log_max_files: 0            # log files of one run kept, oldest removed (0 = all: ~17 GiB a day at 1 Hz)
    max_risk_map_cells: 65536   # a risk map with more cells (256 x 256) is refused (INVALID_INPUT); the last one stays
    log_plan_limit_mib: 8.0     # log bytes per plan: its records past this are not logged, the status says so (0 = no cap)
    goal_queue: 10              # plan_landing goals accepted and unfinished at once (planning included); more: rejected

    site_selection: composition # composition: site-hidden samples, their mean and the admissible ones refined in safe boxes;
                                # divert: free-site SCvx first, then safe boxes nearest its site; retrieval: the
                                # nearest dataset trajectories refined as composition's samples
    fallback: divert            # tried without the model when the selection accepts nothing; none = straight to the cold start
    target_width: 0.3           # largest width of a target's safe box (0 = fixed sites)
    site_box_width: 1.0         # largest width of the safe box a composition candidate's site moves in
    warm_start: divert          # a target's warm start: divert (the free-site solution), diffusion or none
    reachability: true          # screen each site with the 3-DoF reachability SOCP before refining it
    projection: true            # glideslope by projecting denoised estimates (with thrust bounds, box), not negation
    candidates: 16              # diffusion samples per sampling
    sampler: ddim               # ddim, ddpm or dpmpp2m
    steps: 4                    # reverse steps
    seed: 0                     # sampling seed: the same inputs give the same plan
    max_refinements: 4          # candidates refined with SCvx before the cold start
    glideslope_deg: 30.0        # glideslope cone, composed into sampling and imposed on SCvx; 0 = off
    risk_threshold: 0.05        # highest acceptable landing-site risk (risk = OccupancyGrid value / 100)
    propagation_tolerance: 0.001  # max miss of the nonlinear propagation at touchdown (position, velocity)
    constraint_tolerance: 0.0001  # max violation of any node constraint
    deadline_s: 3.0             # wall-clock budget of one plan
    cold_start: true            # try a cold-start SCvx solve when every candidate fails
    out_of_range: cold_start    # state outside the model's training range: cold_start or reject
    range_margin: 0.25          # training range widened by this fraction of its width on both sides
    replan_tolerance: 0.1       # replan from the last accepted plan when the state is within this of it
                                # (max of position and velocity offsets); 0 = always plan fresh
    replan_steps: 2             # reverse steps (the last of steps) a replan's samples run from the noised previous plan

    vehicle:                    # the vehicle (the lander state gives position, velocity, attitude, rate, mass)
      m_dry: 2.2
      T_min: 0.3
      T_max: 5.0
      gimbal_max_deg: 20.0
      tilt_max_deg: 90.0
      w_max_deg_s: 60.0
      landing_box: [-4.0, 4.0, -4.0, 4.0]   # x_min, x_max, y_min, y_max of admissible landing sites
      objective: time           # time or fuel

    composition:                # as config/composition.yaml
      glideslope: {alpha: 0.3, penalty: 0.03, time_scaling: constant}
      risk:
        alpha: 0.05               # the planner's (config/composition.yaml: the paper's 0.3; planning/config.py says why)
        penalty: 2.0
        threshold: 1.0
        nodes: [-5, -4, -3, -2, -1]
        weights: [1.0, 2.0, 2.0, 2.0, 1.0]
        time_scaling: constant
      mcmc: {kind: none, steps: 2, step_scale: 0.1, t_min_fraction: 0.1}

    scvx:                       # as config/scvx.yaml, but at most 25 iterations (planning/config.py)
      max_iterations: 25
      virtual_control_weight: 1000.0
      trust_penalty: 0.02
      trust_penalty_fuel: 0.3
      escalate_after: 20
      escalate_factor: 4.0
      tol_step: 0.05
      tol_defect: 3.0e-05
      t_f_min: 0.2
      t_f_max: 30.0
      t_f_step: 0.4
      rk4_substeps: 4
      backend: clarabel
      inexact_tolerance: 0.0001
      inexact_above: 4.0
