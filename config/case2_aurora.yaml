# Case 2 with an NDI Aurora-like EM tracker: what a rig's tracker gives, not a perfect one.
# 40 Hz, 0.05 mm and 0.002 rad white noise (1-sigma), 25 ms latency, a 5-DOF sensor (roll not
# measured). The controllers run at the tracker's 40 Hz through the tip-state estimator, which is
# told the latency and the 5-DOF sensor. Everything else is case2.yaml.
extends: case2.yaml
description: "Case 2, Aurora-like tracker: 40 Hz, 0.05 mm / 0.002 rad, 25 ms late, 5-DOF"
sim:
  tracker_rate: 40.0        # [Hz]
  tracker_noise_mm: 0.05    # [mm] 1-sigma per axis
  tracker_noise_rad: 0.002  # [rad] 1-sigma per ZYX angle
  tracker_latency: 0.025    # [s] (one sample at 40 Hz)
  tracker_five_dof: true
  seed: 1
estimator:
  latency: 0.025            # [s] the tracker's, as above
  five_dof: true
