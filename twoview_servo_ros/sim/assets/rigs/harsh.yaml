# A hard robot: 0.30 m ahead and 3 cm to the left, pitched 15 deg and rolled 1.5 deg, a
# 120 deg equidistant fisheye; 5 Hz, 250 ms late; a 0.3 s base lag and 5 % wheel slip.
camera: {width: 640, height: 480, hfov_deg: 120.0, distortion_model: equidistant,
         d: [0.02, -0.005, 0.0, 0.0]}
mount: {forward_m: 0.30, left_m: 0.03, height_m: 0.40, roll_deg: 1.5, pitch_deg: 15.0,
        yaw_deg: 0.0}
clock: {camera_hz: 5.0, latency_s: 0.25, detect_s: 0.15, track_s: 0.03}
base: {time_constant_s: 0.30, slip_sigma: 0.05, slip_hold_s: 0.5}
image_profile: harsh
