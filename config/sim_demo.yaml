# The overlay tuned for the rendered demo (make demo): it loads on top of twoview_servo.yaml
# and holds only what it changes, the epipolar gains, rho and d_pi/n_z for the mixed PyBullet
# scene and the (1, -3, 0 deg) start, and the end phase for its noisier pose from H.
# A file per start is what the robustness issue removes; until the defaults home on rendered
# images, this is the demo's tuning.
# Load with: twoview-servo sim --params config/sim_demo.yaml, or for a node
# --ros-args --params-file config/twoview_servo.yaml --params-file config/sim_demo.yaml
/**:
  ros__parameters:
    controller:
      k_c: 0.2              # 1/s: lower than the synthetic default, rendered epipoles are noisier
      k_t: 0.2              # 1/s
      rho: 3.0              # m, about the distance of the demo start (1, -3)
      d_over_nz: -5.0       # m, the plane H locks on in the mixed scene from the demo start
      pose_e0_m: 0.15       # m: the pose from H of the rendered scene is noisier near the goal
      pose_fade: hold       # no bearing within pose_e0_m (hold the heading), full beyond 2x
      pose_phi_h13: false   # off here: on, the rendered run ended 0.4 cm / 0.2 deg off but its
                            # pose verdict did not fire within 120 s (off: 1.6 cm, converged at 100 s)
      focal_online: false   # off here: the simulated camera's focal length is exact; on, the
                            # rendered run ended 0.7 cm off but converged only at 115 s (of 120)
      e_singular_px: 0.0    # px: no forced homography at e_cx = 0, the damped inverse crosses it
