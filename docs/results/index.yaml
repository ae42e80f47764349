# How docs/results.md presents the stored summaries beside this file (one JSON per sweep:
# the command, the commit that first reported it, the report of its --json output without the
# runs). `make docs` writes the page; test/test_docs.py checks that the page is this file's.
# Notes may name a summary's figures as {ok}, {n}, {rate}, {converged}, {precision},
# {recall}, {false_verdicts}, {unclaimed}, {pos_cm[p50]}, {phi_deg[max]}, {end[timed_out]},
# {reapproached}, {wall_min} (twoview_servo_ros/devtools/results.py, fields): write no figure
# of a run by hand.
title: Results
intro: |
  Every figure on this page is read from a stored summary in [results/](results/), written by
  `make docs` (`python -m twoview_servo_ros.devtools.results`); the command under each
  section reproduces it, on the code of the commit named there (a run is a function of its
  start, seed and configuration, so a seed gives the same runs on any machine and with any
  `--workers` or `--engine`). The package defaults (`config/twoview_servo.yaml` and nothing
  else) unless the command says otherwise.

  A run **succeeds** when the ground truth ends within 5 cm and 1 deg of the target pose
  (`core/metrics.py`, `success`). The **verdict** (`converged`) is the controller's own, from
  the images alone: its **precision** is the share of the runs that claim convergence that
  succeed, its **recall** the share of the successful runs that claim it. A false verdict is
  the worst outcome on a robot, since the user believes it. Wall times were taken on a
  2-core virtual machine without a GPU, beside other work: they move with the load.

  What the figures do not cover is in [limitations.md](limitations.md).
groups:
  - id: rendered
    title: The rendered closed loop, ideal camera
    text: |
      `twoview-servo sweep --world sim` draws random starts with the scene in view (z in
      [-10, -1.5] m, |x| <= 0.3 |z|, the heading at the scene within 10 deg), and runs each
      as the lockstep loop of `twoview-servo sim`, in-process through
      `core.pipeline.Pipeline` (the stages the nodes run, the matches as the wire's float32).
      The `ideal` rig is the paper's camera: on the wheel axle, level, a pinhole, 10 Hz in
      lockstep. The scenes are in [scenes.md](scenes.md).
  - id: rigs
    title: A real robot's camera and clock (rigs)
    text: |
      The other rigs (`twoview_servo_ros/sim/assets/rigs/`, described in
      [scenes.md](scenes.md#rigs)) move the camera off the axle, tilt it, give it a real lens,
      a slower rate and a delay, and lag the base. The sweep runs them in-process with a
      latency model: a frame's command acts after the rig's delay plus a fixed compute per
      detection and per tracked frame, and frames that arrive while the pipeline is busy are
      dropped, so a seed still gives the same runs. The nodes believe the rig (the params
      overlay it writes).
  - id: synthetic
    title: The synthetic loop (the paper's section 7.1)
    text: |
      `twoview-servo sweep` without `--world sim`: 3D points, a 640x480 virtual camera, F and
      H estimated from correspondences with sigma = 1 px of image noise (the sweep's default),
      unicycle kinematics (eq. 2); the same servo loop as the rendered runs. The starts are
      farther than the rendered ones: z in [-20, -3] m, |x| <= 0.35 |z|, the heading within
      20 deg.
summaries:
  sweep-sim-planar-n20-seed4:
    group: rendered
    title: Planar scene, 20 random starts (seed 4)
    notes: |
      The planar scene (one textured wall at 9 m) is the homography's home and the epipolar
      model's degeneracy. It used to be where runs parked a few cm beside the goal from the
      far lateral starts ([limitations](limitations.md#near-the-goal)); with the re-approach
      {reapproached} of the {n} runs backed off once, all of them from far lateral starts, and
      {converged} of {n} converged. The sweep of 50 starts of seed 0 on this scene has not
      been rerun since (see the maps and the list at the end).
  sweep-sim-planar-n8-seed3:
    group: rendered
    title: Planar scene, 8 random starts (seed 3)
    notes: |
      A second seed of the same scene: {ok} of {n} within the bounds, the largest final error
      {pos_cm[max]} cm.
  sweep-sim-harsh-rig-n20-seed1:
    group: rigs
    title: Harsh rig, 20 random starts (seed 1)
    notes: |
      The `harsh` rig: 0.30 m ahead of the axle and 3 cm aside, pitched 15 deg and rolled
      1.5 deg, a 120 deg equidistant fisheye, 5 Hz, 250 ms late, `harsh` images, a 0.3 s base
      lag and 5 % wheel slip. These are the first 20 starts of the rig's sweep of 50 (seed 1),
      with the re-approach, the observer's gains per frame and the commands between frames
      from the measured outputs. No false verdict (precision {precision}, recall {recall}).
      The {end[timed_out]} runs that timed out are the {reapproached} that backed off to
      re-approach: both had parked late and were stopped by the 120 s duration on the way back
      in, so their error is mostly along the target axis; one of them is the tail of the
      table ({pos_cm[max]} cm, {phi_deg[max]} deg).
  sweep-sim-paper-rig-n20-seed1:
    group: rigs
    title: Paper rig, 20 random starts (seed 1)
    notes: |
      The `paper` rig is the paper's robot (section 7.2): 480x240 images of a 60 deg camera,
      level at 0.5 m, a 0.75 Hz loop, each frame 100 ms late; the rig sets the servo's timing
      for that rate (T1 60 s, T2 120 s, 180 s to finish). Seed 1 was used to choose that
      timing. Of the {end[timed_out]} runs that timed out, one ended within the bounds
      without a verdict; the others parked a few cm beside the goal with the heading hunting
      by degrees ([limitations](limitations.md#a-real-robots-camera-what-is-measured-and-what-is-not)).
      None lost the target. Measured before the re-approach was added (the report has no
      count of re-approaches); not rerun since.
  sweep-sim-paper-rig-n20-seed5:
    group: rigs
    title: Paper rig, 20 random starts (seed 5, not used for tuning)
    notes: |
      The same rig and timing on seed 5, which was not looked at while choosing them: {ok} of
      {n}. {end[target_lost]} runs lost the target (their matches fell to a handful; they are
      the tail of the table); most of the {end[timed_out]} that timed out parked a few
      cm beside the goal with the heading hunting, as on seed 1. No false verdict. Measured
      before the re-approach was added; not rerun since.
  sweep-synthetic-mixed-n200-seed0:
    group: synthetic
    title: Mixed scene, 200 random starts (seed 0)
    notes: |
      With the re-approach. {false_verdicts} false verdicts (precision {precision}): both
      from far starts with a large lateral offset, claimed a few cm outside the bounds, beside
      the goal: the lateral residual the verdict cannot see
      ([limitations](limitations.md#the-verdict-can-be-fooled-by-a-lateral-residual)). The
      third failure timed out from the farthest lateral start. {unclaimed} runs within the
      bounds timed out without a verdict (recall {recall}). No run backed off: the synthetic
      scene's plane stands where `controller.d_over_nz` says.
maps:
  - title: Rendered sweep, mixed scene, 50 random starts (seed 0)
    png: docs/rendered_sweep_mixed.png
    command: twoview-servo sweep --world sim --scene mixed --n 50 --seed 0 --plot docs/rendered_sweep_mixed.png
    commit: c1d912a
  - title: Rendered sweep, planar scene, 50 random starts (seed 0)
    png: docs/rendered_sweep_planar.png
    command: twoview-servo sweep --world sim --scene planar --n 50 --seed 0 --plot docs/rendered_sweep_planar.png
    commit: e1a8e7b
  - title: Rendered sweep, general scene, 50 random starts (seed 0)
    png: docs/rendered_sweep_general.png
    command: twoview-servo sweep --world sim --scene general --n 50 --seed 0 --plot docs/rendered_sweep_general.png
    commit: ce9bd30
  - title: Typical rig, 20 random starts (seed 1)
    png: docs/rendered_sweep_typical.png
    command: twoview-servo sweep --world sim --rig typical --n 20 --seed 1 --plot docs/rendered_sweep_typical.png
    commit: dced276
  - title: Harsh rig, 50 random starts (seed 1)
    png: docs/rendered_sweep_harsh.png
    command: twoview-servo sweep --world sim --rig harsh --n 50 --seed 1 --plot docs/rendered_sweep_harsh.png
    commit: 60ef7cb
unstored:
  - what: rendered sweeps of 50 starts, clean images, each scene
    command: twoview-servo sweep --world sim --scene planar|general|mixed --n 50 --seed 0 --json r.json
  - what: the same with the plane distance learnt from the start (P sets `controller.scale_online` true)
    command: twoview-servo sweep --world sim --scene planar|general|mixed --n 50 --seed 0 --params P --json r.json
  - what: camera-like images on the mixed scene (noise, blur, JPEG, a lighting change)
    command: twoview-servo sweep --world sim --image-profile realistic|harsh --n 10 --seed 0 --json r.json
  - what: "a closed-loop comparison of the front ends: bench's strong OpenCV baseline before the same servo"
    command: twoview-servo sweep --world sim --front strong --n 10 --seed 0 --json r.json
  - what: tracking carried longer between detections (P sets `matcher.track_frames` 10)
    command: twoview-servo sweep --world sim --n 50 --seed 0 --params P --json r.json
  - what: the typical rig's sweep (its success map is above)
    command: twoview-servo sweep --world sim --rig typical --n 20 --seed 1 --json r.json
  - what: the harsh rig's sweep of 50 (its success map is above)
    command: twoview-servo sweep --world sim --rig harsh --n 50 --seed 1 --json r.json
  - what: the demo through the four node processes, from the paper's real start (1, -3, 0)
    command: make demo
  - what: synthetic sweep of 200 starts, general scene (no dominant plane)
    command: twoview-servo sweep --n 200 --scene general --seed 0 --json r.json
  - what: synthetic plane distance half and twice the truth (P sets `controller.d_over_nz` -4.0 or -16.0)
    command: twoview-servo sweep --n 100 --seed 0 --params P --json r.json
  - what: the paper's starts in the synthetic loop, noise-free and with sigma = 1 px
    command: twoview-servo synth --start X Z PHI --noise-px 1 --seed S --json s.json
  - what: the focal length 0.8 to 1.2 times the configured one, the paper's starts
    command: twoview-servo synth --start X Z PHI --noise-px 1 --focal-scale F --json s.json
  - what: the paper's Figs. 3, 5, 7, 8, 9, 10 and their table of final errors
    command: twoview-servo paper --out out/paper
  - what: speed and accuracy of the front end against the tutorial and strong baselines ([bench.md](bench.md))
    command: twoview-servo bench --json b.json
