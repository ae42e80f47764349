# The paper's Pioneer P3-DX (section 7.2): 480x240 images of a 60 deg camera, level on top of
# the robot (0.5 m), a 0.75 Hz loop, each frame 100 ms late.
camera: {width: 480, height: 240, hfov_deg: 60.0, distortion_model: '', d: []}
mount: {forward_m: 0.0, left_m: 0.0, height_m: 0.50, roll_deg: 0.0, pitch_deg: 0.0,
        yaw_deg: 0.0}
clock: {camera_hz: 0.75, latency_s: 0.10, detect_s: 0.0, track_s: 0.0}
base: {time_constant_s: 0.0, slip_sigma: 0.0}
image_profile: clean
# The servo's timing for 0.75 Hz: T2 = 120 s is 90 frames for the whole motion (80 s were
# 60), slower trajectories between frames 1.3 s apart; 180 s (1.5 T2) to finish. Measured,
# 20 random starts: seed 1, 17 home (13 with the defaults' 40 / 80 / 120 s), none lost the
# target; seed 5 (not used to choose it), 13 home (docs/results.md).
servo: {T1: 60.0, T2: 120.0, duration_s: 180.0}
