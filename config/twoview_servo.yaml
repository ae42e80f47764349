# Parameters of the whole pipeline (ROS 2 params file).
# Load with: ros2 run twoview_servo_ros <node> --ros-args --params-file config/twoview_servo.yaml
# The non-ROS tools read the same file: twoview-servo synth --params config/twoview_servo.yaml
/**:
  ros__parameters:
    controller:
      T1: 40.0              # s, end of the pre-phase (eq. 6, 12)
      T2: 80.0              # s, the outputs reach their final values (eq. 4, 5, 10, 11)
      k_c: 0.5              # 1/s, gain on e_cx (Table 1)
      k_t: 0.5              # 1/s, gain on e_tx
      k_13: 0.2             # 1/s, gain on h13
      k_33: 0.2             # 1/s, gain on h33
      rho: 10.0             # m, magnitude of the constant replacing the distance (Table 1)
      d_over_nz: -8.0       # m, the constant d_pi / n_z (negative: plane ahead of the target)
      rho_mode: constant    # constant (Table 1) | homography (the distance from H, >= rho_min)
      rho_min: 0.3          # m
      epipolar_increment: 0.1
      h13_goal: psi         # 'paper' (-2/3 h13(0)) or 'psi' (h13 = gain alpha psi at T1)
      h13_psi_gain: 2.0
      h13_taper: false      # fade eq. 10 out over the last horizon_min_s before T2
      output_filter: 1.0    # alpha-beta tracking of the measured outputs (1: none)
      homography_law: pose  # pose (posture law on the pose from H) | paper (Table 1, eq. 10-12)
      pose_gamma: 0.15      # 1/s, v = gamma e cos(a) (Aicardi et al. 1995)
      pose_k: 0.6           # 1/s, w = k a + gamma cos(a) sin(a) / a (a + h theta)
      pose_h: 1.5
      pose_e0_m: 0.07       # m, the goal's bearing fades out within about this distance
      pose_fade: quartic    # quartic | hold (no bearing within pose_e0_m, full beyond 2x)
      pose_blend_s: 2.0     # s, fade-out of the continuity offset of the pose law
      pose_filter_xz: 0.1   # pose observer: correction gain of x, z (prediction: the command)
      pose_filter_phi: 0.3  # pose observer: correction gain of phi
      pose_phi_epipoles_m: 0.3  # heading from the epipoles beyond this distance (0: never)
      pose_phi_h13: true    # heading from h13 near the goal (within about pose_e0_m)
      focal_online: true    # pose law: estimate the focal length from H (a bad calibration)
      focal_prior: 0.05     # weight of the configured focal length (one frame at 28 deg)
      focal_band: 0.15      # use the estimate only once it is over 15 % off (noise reads 3-7 %)
      scale_online: false   # estimate d_pi / n_z from the commanded motion (d_over_nz: its prior)
      pre_phase: true
      blend_s: 8.0          # s, fade-out of the continuity offset after a switch
      horizon_min_s: 20.0   # s, least time left to the homography when it starts late
      e_singular_px: 10.0   # px, |e_cx| under which L_F counts as singular (-> homography)
      converge_pose_m: 0.02  # m, pose law: converged within this distance (observed pose)
      converge_phi_deg: 0.5  # deg, and heading, for 5 converge_hold_s (or half both for 1)
      converge_h13_px: 2.0   # px (~0.2 deg at alpha_x = 554), paper law
      converge_h33: 0.002
      converge_hold_s: 2.0
      give_up_s: 5.0         # s, end the run (robot stopped) after this long without a valid model
    policy:
      name: inliers         # inliers | parallax | epipole_jump | schedule | epipolar | homography
      inlier_margin: 0.25
      parallax_px: 3.0
      epipole_jump_px: 40.0
      min_dwell_s: 1.0
      final_fraction: 0.9   # homography from final_fraction * T2 on (Prop. 6.3)
    estimator:
      f_method: planar      # planar | magsac | ransac | lmeds | usac_default | usac_accurate
      f_threshold_px: 1.5
      h_method: planar
      h_threshold_px: 2.5
      min_matches: 12
      min_inliers: 10
      planar_ratio: 0.95
      h_prior_keep: 0.7     # keep last frame's plane while it has 70 % of the best support
      seed: 0
    matcher:
      detector: sift        # scale-robust: ORB (3 levels) matches 6-11 F inliers at 7-20 m
      n_features: 1000
      ratio: 0.8            # Lowe's ratio test
      cross_check: true
      max_matches: 0        # 0: keep all
      grid_rows: 1
      grid_cols: 1
      min_target_features: 8
      orb_n_levels: 3       # measured (bench): 3 pyramid levels halve the epipole error here

# Per-node settings (the nodes of twoview_servo_ros.nodes). A node section beats a plain
# `-p name:=value` on the command line (that is a /** value); override these with
# `-p p3dx_sim:name:=value`, as `twoview-servo sim` does.
/p3dx_sim:
  ros__parameters:
    scene: mixed            # planar | general | mixed
    seed: 0
    camera_rate_hz: 10.0
    physics_hz: 240.0
    camera:
      width: 640
      height: 480
      hfov_deg: 60.0
    start_x: 1.0            # m, paper frame (the paper's real-robot start)
    start_z: -3.0
    start_phi_deg: 0.0
    lockstep: false
    lockstep_timeout_s: 2.0
/feature_matcher:
  ros__parameters:
    target_image_path: ''   # empty: target/image topic or the capture_target service
/model_estimator:
  ros__parameters:
    camera:                 # fallback intrinsics until camera/camera_info arrives
      alpha_x: 554.2562584220407
      alpha_y: 554.2562584220407
      cx: 320.0
      cy: 239.0
      width: 640
      height: 480
/switching_controller:
  ros__parameters:
    camera:
      alpha_x: 554.2562584220407
    use_stamped: false
    autostart: false
    watchdog_timeout_s: 0.5
