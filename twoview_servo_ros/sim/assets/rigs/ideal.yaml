# The paper's camera: on the axle, level, a pinhole, 10 Hz in lockstep; the base follows each
# command at once. Every figure measured before rigs existed is of this rig.
camera: {width: 640, height: 480, hfov_deg: 60.0, distortion_model: '', d: []}
mount: {forward_m: 0.0, left_m: 0.0, height_m: 0.45, roll_deg: 0.0, pitch_deg: 0.0,
        yaw_deg: 0.0}
clock: {camera_hz: 10.0, latency_s: 0.0, detect_s: 0.0, track_s: 0.0}
base: {time_constant_s: 0.0, slip_sigma: 0.0}
image_profile: clean
