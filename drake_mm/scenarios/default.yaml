# The default drake-mm scenario, spelled out (identical to drake_mm.config.Scenario()).
# Copy it, change what you need, and pass it with --scenario-file; or override single values
# with --scenario-text "{control: {dt: 1.0}}". Unknown keys are an error. SI units (m, s, rad).
default:
  directives: package://drake_mm_models/scene.dmd.yaml
  # TCP frames in the object frame O (bottom-face centre, z up): z_G = approach, y_G = closing.
  grasps:
  - name: side_minus_x
    p_OG: [0.0, 0.0, 0.075]
    approach: [-1.0, 0.0, 0.0]
    closing: [0.0, 1.0, 0.0]
  - name: side_plus_x
    p_OG: [0.0, 0.0, 0.075]
    approach: [1.0, 0.0, 0.0]
    closing: [0.0, -1.0, 0.0]
  - name: top
    p_OG: [0.0, 0.0, 0.12]
    approach: [0.0, 0.0, -1.0]
    closing: [0.0, -1.0, 0.0]
  base:
    v_max: 0.1        # m/s (paper, Section VI-A)
    omega_max: 0.25   # rad/s
    accel_max: 0.5    # m/s^2, simulator only (drake_mm/sim; MiR-class base)
    alpha_max: 1.0    # rad/s^2, simulator only
  arm:
    velocity_max: 0.5       # rad/s (paper)
    acceleration_max: 0.25  # rad/s^2 (paper)
    tucked: [3.141592653589793, -2.2, -2.6, 0.0, -1.5707963267948966, 0.0]
  control:
    dt: 1.5               # s per control step (DESIGN.md)
    horizon: 25           # steps
    collision_substeps: 3 # SceneGraph queries per step
  noise:
    position_per_m: 0.01  # sigma_xy = 1 % of the object-to-robot distance
    yaw_per_m: 0.01       # sigma_yaw = 0.01 rad per metre
  sampler:
    start_distance: [2.5, 3.0]
    heading_error_deg: 20.0
    random_heading: false
    object_yaw: [-3.141592653589793, 3.141592653589793]
  ik:
    position_tolerance: 1.0e-05
    orientation_tolerance: 0.0001
    minimum_distance: 0.0
    influence_distance: 0.05
    duplicate_tolerance: 0.01
  # Planning (optimization/), navigation and the learners' rewards (rl/).
  irm:
    position_step: 0.02
    yaw_step_deg: 5.0
    radius_min: 0.72
    radius_max: 1.5
    cache_dir: ''
    workers: 2
  navigation:
    table_margin: 0.02
    nlp_intervals: 40
    final_approach: 0.3
    barrier_rate: 1.0
  planners:
    pbp_radius: 0.9
    pbp_count: 16
    mni_ik_weight: 2.0
    mnmm_manipulability_weight: 100.0
    mnmm_pregrasp_offset: 0.1
    mnmm_seeds: 3
    mnmm_min_distance: 0.03
    mnmm_solver: fast
    max_replans: 3
    replan: true
    max_steps: 80
  rewards:
    alpha1: 5000.0
    alpha2: -100000.0
    alpha3: 100000.0
    alpha4: 100000.0
    alpha5: 500000.0
    alpha6: -50000.0
    alpha7: 50000.0
    tau_time: 10000.0
    tau_grasp: 0.8
    no_grasp_penalty: -50000.0
    scale: 0.0001
  # Execution rules (drake_mm/execution.py): those of ours / train --execution ours; the
  # -servo planners take grasp_check, final_servo and arm_guard of them.
  execution:
    rules: [grasp_check, veto_guard, stall_grasp, eager_grasp, final_servo, base_lookahead,
            arm_guard]
    sigmas: 2.0                 # grasp check margin, noise standard deviations
    stall_distance: 0.01        # m in one control step: the base has stopped
    servo_fractions: [1.0, 0.75, 0.5, 0.25]
    servo_standoffs: [0.04, 0.06, 0.08, 0.10, 0.12, 0.14]  # m back along the approach
    servo_sigmas: 3.0           # the servo path's margin: every pose within 3 sigma misses it
    lookahead_grid: [3, 5]      # (a_v, a_omega) values the base lookahead tries
  # The closed-loop simulation in Drake's Simulator (drake_mm/sim, drake-mm simulate).
  sim:
    time_step: 0.01             # s, discrete MultibodyPlant
    tracking_bandwidth: 20.0    # rad/s, inverse-dynamics tracking (kp = w^2, kd = 2 w)
    contact_period: 0.0         # s between contact checks; 0: every plant step
# A named variant: ground-truth observations (Fig. 7 of the paper).
ground_truth:
  noise:
    position_per_m: 0.0
    yaw_per_m: 0.0
# A named variant: the authors' public robot model gives the three wrist joints twice the
# shoulder/elbow speed; here both limits are doubled for the wrists (issue 7, DESIGN.md).
authors-limits:
  arm:
    velocity_max: [0.5, 0.5, 0.5, 1.0, 1.0, 1.0]
    acceleration_max: [0.25, 0.25, 0.25, 0.5, 0.5, 0.5]
