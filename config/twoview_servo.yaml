# Parameters of the whole pipeline (ROS 2 params file).
# Load with: ros2 run twoview_servo_ros <node> --ros-args --params-file config/twoview_servo.yaml
# The non-ROS tools read the same file: twoview-servo synth --params config/twoview_servo.yaml
# This file is written from core/schema.py (python -m twoview_servo_ros.devtools.docs): edit
# core/schema.py, the dataclass default or core/ranges.py, not these lines.
/**:
  ros__parameters:
    controller:
      T1: 40.0  # s: end of the pre-phase (eq. 6, 12); 0 skips it
      T2: 80.0  # s: time at which the outputs reach their goal (eq. 4, 5, 10, 11)
      k_c: 0.5  # 1/s: gain on e_cx, epipolar law (Table 1)
      k_t: 0.5  # 1/s: gain on e_tx, epipolar law (Table 1)
      k_13: 0.2  # 1/s: gain on h13, homography law (Table 1)
      k_33: 0.2  # 1/s: gain on h33, homography law (Table 1)
      rho: 10.0  # m: magnitude of the constant that replaces the unknown distance (Table 1)
      rho_mode: constant  # constant: rho as set; homography: the distance measured from H (eq. 9), at least rho_min
      rho_min: 0.3  # m: least distance taken from H with rho_mode homography
      d_over_nz: -8.0  # m: d_pi / n_z of the scene plane (eq. 9), negative for a plane ahead; the prior of scale_online
      epipolar_increment: 0.1  # pre-phase rise of e_tx: e_tx^d(T1/2) = (1 + increment) e_tx(0) (eq. 6; the paper: 10 %)
      h13_T1_ratio: -0.6666666666666666  # h13^d(T1) / h13(0) with h13_goal 'paper' (eq. 12: -2/3)
      h13_goal: psi  # paper: h13^d(T1) = h13_T1_ratio h13(0); psi: h13^d(T1) = h13_psi_gain alpha_x psi(0), whatever the plane distance
      h13_psi_gain: 2.0  # c = h13 / (alpha_x psi) aimed at by h13_goal psi; above 1 the robot closes on the target axis (eq. 10)
      h13_taper: false  # fade eq. 10 out over the last horizon_min_s before T2
      pre_phase: true  # run the pre-phase of section 3.3 / eq. 12 when it is needed
      psi_min_deg: 0.5  # deg: a line-of-sight angle psi below this counts as zero (no pre-phase for h13_goal psi)
      psi_filter: 0.5  # smoothing of psi and its rate (1: none)
      blend_s: 8.0  # s: fade-out of the continuity offset after a switch (section 5)
      horizon_min_s: 20.0  # s: least time left to the homography law when it starts late
      e_singular_px: 10.0  # px: |e_cx| under which L_F counts as singular: homography law (Prop. 6.1)
      output_filter: 1.0  # alpha-beta tracking gain of the measured outputs (1: none)
      homography_law: pose  # pose: posture law on the pose from H (eq. 9); paper: Table 1 with eq. 10-12
      pose_gamma: 0.15  # 1/s: posture law, v = gamma e cos(a) (Aicardi et al. 1995)
      pose_k: 0.6  # 1/s: posture law, w = k a + gamma cos(a) sin(a) / a (a + h theta)
      pose_h: 1.5  # posture law, weight of the heading theta in w
      pose_e0: 0.00875  # the goal's bearing fades out within about e0, this fraction of the plane distance (-d_over_nz: 7 cm at 8 m, or the learnt one in use where farther)
      pose_fade: quartic  # quartic: the bearing fades as (e / e0)^4; hold: none within e0, all beyond 2 e0
      pose_blend_s: 2.0  # s: fade-out of the continuity offset of the posture law
      pose_filter_xz: 0.1  # pose observer: correction gain of x, z by H (prediction: the command)
      pose_filter_phi: 0.3  # pose observer: correction gain of phi
      pose_phi_epipoles_m: 0.3  # m: the observer takes the heading from the epipoles beyond this distance (0: never)
      pose_phi_h13: true  # the observer takes the heading from h13 near the goal (within about e0, pose_e0)
      focal_online: true  # posture law: estimate the focal length from H where its plane faces the target camera (a bad calibration)
      focal_prior: 0.05  # weight of the configured focal length in that estimate
      focal_band: 0.15  # use the estimate once it is more than this fraction off the configured one (noise reads 3-7 %)
      focal_margin: 0.06  # posture law: shorten an estimated focal length in use by its distance from the configured one, at most this fraction
      scale_online: false  # estimate d_pi / n_z from the commanded motion (core/scale.py) and use it from the start; d_over_nz is its prior
      scale_band: 0.5  # without scale_online, use that estimate once it puts the plane more than this fraction farther than d_over_nz (a prior too short slows the end phase); 3: never
      converge_pose_m: 0.04  # m: verdict, posture law: the farthest it accepts (observed pose), once parked there for 5 converge_hold_s; half of it for 5 converge_hold_s, a quarter for one
      converge_phi_deg: 1.0  # deg: verdict, posture law: and inside this heading (the same three tiers)
      converge_h13_px: 2.0  # px: verdict, homography_law 'paper': |h13| inside this
      converge_h33: 0.002  # verdict, homography_law 'paper': |h33 - 1| inside this
      converge_hold_s: 2.0  # s: how long the verdict waits inside the inner tier
      reapproach_e0: 5.0  # parked beside the goal, back off to a point this many fade distances (pose_e0) behind it and re-approach (0: never)
      reapproach_after_s: 10.0  # s: parked beside the goal (outside the tolerances) this long before backing off
      reapproach_max: 2  # back-offs at most per run
      give_up_s: 5.0  # s: no valid model for this long: the run ends (no_model or target_lost) and the robot stops
    policy:
      name: inliers  # how the model is selected: inlier support, parallax, epipole jumps, a fixed schedule, or one law alone
      inlier_margin: 0.25  # inliers: epipolar from (1 + margin) x H support on, homography again below (1 + margin / 2) x
      parallax_px: 3.0  # px: parallax: epipolar while the off-plane parallax is at least this
      epipole_jump_px: 40.0  # px: epipole_jump: latch the homography once the epipoles jump more than this
      schedule_s: []  # s: schedule: the switch times (Fig. 8), increasing
      schedule_start: 1  # schedule: the first model (1 epipolar, 0 homography)
      min_dwell_s: 1.0  # s: least time between two switches of the policy
      final_homography_s: -1.0  # s: latch the homography law from this time (< 0: final_fraction T2)
      final_fraction: 0.9  # latch the homography law from this fraction of T2 (Prop. 6.3)
      force_degeneracies: true  # switch away from a degenerate model (e_cx near 0, the end of the motion) whatever the policy says
    estimator:
      f_method: planar  # planar: the planar-motion F by 3-point RANSAC; the others: OpenCV's general F
      f_threshold_px: 1.5  # px: RANSAC inlier threshold of F (distance to the epipolar line)
      h_method: planar  # planar: the 4-unknown H of a vertical plane by 2-point RANSAC (eq. 9); the others: OpenCV's general H
      h_threshold_px: 2.5  # px: RANSAC inlier threshold of H (transfer error)
      confidence: 0.999  # RANSAC confidence: the iterations stop once it is reached
      max_iters: 1000  # RANSAC iterations at most
      min_matches: 12  # fewer matches than this: no model this frame
      min_inliers: 10  # a model with fewer inliers is invalid
      planar_ratio: 0.95  # F is degenerate when H explains this fraction of its inliers (planar scene or short baseline)
      h_prior_keep: 0.7  # keep the last frame's plane while it has this fraction of the best plane's support
      seed: 0  # RANSAC seed: a seed and a config give the same run
    mount:
      forward_m: 0.0  # m: the optical centre's offset ahead of the wheel axle (base_link x): the controller's kinematics
      left_m: 0.0  # m: the optical centre's offset to the left of the axle midpoint (base_link y)
      height_m: 0.45  # m: the optical centre above the floor (the simulator; planar motion does not need it)
      roll_deg: 0.0  # deg: camera_link's roll about base_link x (URDF rpy): matched points are rotated into a level camera
      pitch_deg: 0.0  # deg: camera_link's pitch about y, positive looking down (URDF rpy)
      yaw_deg: 0.0  # deg: camera_link's yaw about z, positive looking left (URDF rpy)
    matcher:
      detector: sift  # feature detector (those of the installed OpenCV); SIFT holds matches across the scale change of far starts
      n_features: 1000  # strongest keypoints kept per image
      ratio: 0.8  # Lowe's ratio test: keep a match when d1 / d2 < ratio
      cross_check: true  # also require the target keypoint's best match to be the current one
      max_matches: 0  # keep the best this many (lowest ratio); 0 keeps all
      grid_rows: 1  # spread keypoints over a grid of this many rows (1 x 1: off)
      grid_cols: 1  # and this many columns
      min_target_features: 8  # fewer target keypoints than this is an error
      mono: luma  # colour to grey: luma (ITU-R 601), green or mean
      orb_scale_factor: 1.2  # ORB pyramid scale step
      orb_n_levels: 3  # ORB pyramid levels (3: better near epipoles, the bench)
      orb_fast_threshold: 20  # ORB's FAST threshold
      sift_contrast_threshold: 0.04  # SIFT's contrast threshold
      track_frames: 3  # frames a detection's matches are carried by optical flow before the next detection (0: detect in every frame)
      track_min_fraction: 0.5  # detect sooner when fewer than this fraction of the detection's matches are still tracked
    use_egl: false  # (p3dx_sim) render with the EGL plugin (GPU) if available
    image_profile: clean  # (p3dx_sim) camera realism of the rendered frames (sim.image_profiles: noise, blur, JPEG, a lighting change between the target capture and homing; noise seeded by seed and frame)
    best_effort_input: false  # (feature_matcher) subscribe camera/image_raw best-effort (to match a best-effort camera driver)
    image_transport: raw  # (feature_matcher, model_estimator) raw: sensor_msgs/Image on camera/image_raw; compressed: sensor_msgs/CompressedImage (JPEG, PNG) on camera/image_raw/compressed (the matcher's target too, on target/image/compressed); the estimator's debug view takes the matcher's
    debug_image_max_hz: 5.0  # (model_estimator) Hz: most two_view/debug_image frames per second of image time, drawn only while subscribed (0: never)
    limits:
      v_max: 1.2  # (switching_controller) m/s: most commanded speed (core.p3dx.VelocityLimits, applied by p3dx.saturate)
      w_max: 5.2  # (switching_controller) rad/s: most commanded turn rate (core.p3dx.VelocityLimits, applied by p3dx.saturate)
      a_max: 0.3  # (switching_controller) m/s^2: most commanded acceleration (core.p3dx.VelocityLimits, applied by p3dx.saturate)
      alpha_max: 1.0  # (switching_controller) rad/s^2: most commanded angular acceleration (core.p3dx.VelocityLimits, applied by p3dx.saturate)

# Per-node settings (the nodes of twoview_servo_ros.nodes). A node section beats a plain
# `-p name:=value` on the command line (that is a /** value); override these with
# `-p p3dx_sim:name:=value`, as `twoview-servo sim` does.
/p3dx_sim:
  ros__parameters:
    scene: mixed  # the simulated world: planar, general, mixed (procedural textures) or photo (the mixed layout textured with photographs)
    seed: 0  # seed of the scene (textures and layout), of the wheel slip and of the image noise
    camera_rate_hz: 10.0  # Hz: frames per simulated second
    physics_hz: 240.0  # Hz: physics substeps per simulated second
    camera:
      width: 640  # px: image width: the simulator's images; the estimator's fallback until camera/camera_info arrives
      height: 480  # px: image height: the simulator's images; the estimator's fallback until camera/camera_info arrives
      hfov_deg: 60.0  # deg: horizontal field of view of the simulated image as delivered (distorted, with a lens)
      distortion_model: ''  # lens model, as camera_info names it: '' (none), plumb_bob, rational_polynomial or equidistant; the simulator's lens, the estimator's fallback until camera/camera_info arrives (a lens it cannot use: no geometry, named in the diagnostics)
      d: [0.0]  # lens coefficients (5 plumb_bob, 8 rational_polynomial, 4 equidistant; all zero: none): the simulator's lens, the estimator's fallback
    camera_latency_s: 0.0  # s: from a frame's exposure (its stamp) to its publication, the world moving on meanwhile: a real camera's delay
    base:
      time_constant_s: 0.0  # s: first-order lag of the wheel speeds behind the commanded ones (0: none)
      slip_sigma: 0.0  # wheel slip: each wheel speed scaled by 1 + N(0, sigma), redrawn every 0.5 s, seeded by seed (0: none)
    start_x: 1.0  # m: start pose x, paper frame (the paper's real-robot start)
    start_z: -3.0  # m: start pose z, paper frame (the target at 0)
    start_phi_deg: 0.0  # deg: start heading, paper frame
    lockstep: false  # step only after a cmd_vel answered the last frame (repeatable runs); false: real time
    lockstep_timeout_s: 2.0  # s: wall time to wait for cmd_vel in lockstep before stepping with the last command
/feature_matcher:
  ros__parameters:
    target_image_path: ''  # target image file (cv2.imread), read once at start; empty: the target/image topic or the capture_target service
/model_estimator:
  ros__parameters:
    camera:
      alpha_x: 554.2562584220407  # px: focal length until camera/camera_info arrives: the estimator's fallback intrinsics, the controller's gains (default: the simulator's camera)
      alpha_y: 554.2562584220407  # px: vertical focal length, the estimator's fallback until camera/camera_info arrives
      cx: 320.0  # px: principal point x, the estimator's fallback until camera/camera_info arrives (the simulator's: W / 2)
      cy: 239.0  # px: principal point y, the estimator's fallback until camera/camera_info arrives (the simulator's rendered image: H / 2 - 1)
      width: 640  # px: image width: the simulator's images; the estimator's fallback until camera/camera_info arrives
      height: 480  # px: image height: the simulator's images; the estimator's fallback until camera/camera_info arrives
      distortion_model: ''  # lens model, as camera_info names it: '' (none), plumb_bob, rational_polynomial or equidistant; the simulator's lens, the estimator's fallback until camera/camera_info arrives (a lens it cannot use: no geometry, named in the diagnostics)
      d: [0.0]  # lens coefficients (5 plumb_bob, 8 rational_polynomial, 4 equidistant; all zero: none): the simulator's lens, the estimator's fallback
/switching_controller:
  ros__parameters:
    camera:
      alpha_x: 554.2562584220407  # px: focal length until camera/camera_info arrives: the estimator's fallback intrinsics, the controller's gains (default: the simulator's camera)
    use_stamped: false  # publish cmd_vel as TwistStamped instead of Twist
    autostart: false  # start servoing without waiting for the start service
    watchdog_timeout_s: 0.5  # s: node clock without geometry before the robot is stopped (three frame periods where the camera is slower)
    control_rate_hz: 0.0  # Hz: between the frames of a camera slower than this, commands at this rate (node clock) from the pose predicted with the commands sent (0: answer frames only; not with the lockstep simulator, whose clock stands still between frames)
/bag_record:
  ros__parameters:
    topics: [camera/image_raw, camera/camera_info, cmd_vel, servo/state, two_view/geometry, odom, clock]  # topics to record: name (type from the graph) or name:pkg/msg/Type (subscribed at once)
    output: ''  # bag directory to create, never overwritten (empty: rosbag2_<UTC time>)
    storage: mcap  # storage plugin of the bag
    max_bytes: 0  # bytes: split the bag past this size per file (0: never)
    max_duration_s: 0.0  # s: split the bag past this duration per file (0: never)
    discovery_period_s: 0.5  # s: between searches of the graph for topics not yet subscribed
/bag_play:
  ros__parameters:
    bag: ''  # the rosbag2 directory (or one .mcap / .db3 file) to play; required
    rate: 1.0  # playback speed factor (2: twice as fast)
    start_offset_s: 0.0  # s: skip this much at the start of the bag
    delay_s: 0.0  # s: wall time to wait before the first message
    wait_for_subscribers_s: 0.0  # s: wait up to this long for every played topic to have a subscriber
    loop: false  # play again at the end
    clock: false  # publish /clock from the bag's time (the bag's own /clock is then not played)
    clock_rate_hz: 40.0  # Hz: /clock publication rate while waiting
    remap: ['']  # topic renames "from:=to" (empty strings are ignored)
    topics: ['']  # topics to play (empty: all)
    exit_when_done: true  # shut down after the last message (as ros2 bag play)
