# Case 2 (config/case2.yaml, TUNED set) on a true needle that is not the model: every controller
# keeps case2's `needle` section, the sim integrates the `plant` below (docs/derivation.md, "The
# true plant apart from the model"). Nothing tuned for it. Units: mm, s.
extends: case2.yaml
description: "Case 2 on a mismatched plant: 15 % more curvature, a stiffer layer from 40 mm, a 50 ms actuator lag"
plant:
  kmax_scale: 1.15         # the true Kmax is 15 % above the model's 0.015 1/mm: the model's EFM fit
                           # is off, on the side that keeps the path feasible (more curvature than planned)
  kmin_scale: 1.15         # the same for Kmin, so that Kmin/Kmax (the EFM's shape, eq. 16) stays the model's
  layers:                  # tissue layers by insertion depth (mm); K of the true needle times scale
    - {from_mm: 40.0, scale: 0.85}   # a stiffer layer from 40 mm on: 0.85 x 1.15 = 0.98 of the model's
                                     # K, just below it, where the path's curvature still peaks
  actuator_tau: 0.05       # [s] first-order lag of the segment drives: 5 control periods at 100 Hz,
                           # a plausible servo bandwidth (3 Hz) for a 2 mm/s lead-screw segment
