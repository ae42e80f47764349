# A robot of today: the camera 0.20 m ahead of the axle, 0.35 m high, pitched 8 deg down,
# a 90 deg lens with barrel distortion; 15 Hz, each frame 100 ms late, detection frames
# costing 150 ms of compute and tracked ones 30 ms; a base lag of 0.15 s.
camera: {width: 640, height: 480, hfov_deg: 90.0, distortion_model: plumb_bob,
         d: [-0.25, 0.07, 0.0, 0.0, 0.0]}
mount: {forward_m: 0.20, left_m: 0.0, height_m: 0.35, roll_deg: 0.0, pitch_deg: 8.0,
        yaw_deg: 0.0}
clock: {camera_hz: 15.0, latency_s: 0.10, detect_s: 0.15, track_s: 0.03}
base: {time_constant_s: 0.15, slip_sigma: 0.0}
image_profile: realistic
