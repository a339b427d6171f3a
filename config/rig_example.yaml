# A template for the real rig: Case 1's tuned controllers, a serial segment actuator, an EM tracker
# streamed by PLUS Server (or 3D Slicer) over OpenIGTLink, and the surgeon's view in 3D Slicer.
# Copy it, change the marked lines, and run in real time:
#     .venv/bin/pbn run --config config/my_rig.yaml --clock wall --record runs/rig.mcap
# Without the hardware it stops at once, naming what is missing (the serial port).
# README "Running on a real rig" explains every part; units: mm, s, rad.
extends: case1.yaml
description: "Rig template: serial actuator, OpenIGTLink tracker, 3D Slicer view"
graph:
  # CHANGE: your driver (module:Class) and its driver.* parameters; driver_timeout [s]
  sim: "pbn_drivers.driver_node --ros-args -p driver:=pbn_drivers.serial_driver:SerialLineDriver -p driver.port:=/dev/ttyUSB0 -p driver.baud:=115200 -p driver_timeout:=1.0"
  tracker: pbn_tracking.igtl_node
  compose: [estimator+hlc+llc+allocator]   # estimator and controllers in one process: ~30 us hops (docs/design.md)
  realtime_priority: 20          # SCHED_FIFO for the pose -> command chain; needs rtprio (README)
  slicer: true                   # tip pose and path to 3D Slicer (port 18945)
igtl:
  host: 127.0.0.1                # CHANGE: the PLUS Server / Slicer computer
  port: 18944
  device: NeedleToTracker        # CHANGE: the TRANSFORM's device name in your PLUS config
tracking:
  rate_hz: 100.0                 # [Hz] poll >= the tracker's rate
  # CHANGE: from your calibration; 16 numbers, row-major, mm
  registration: [1.0, 0.0, 0.0, 0.0,  0.0, 1.0, 0.0, 0.0,  0.0, 0.0, 1.0, 0.0,  0.0, 0.0, 0.0, 1.0]
  tip_offset:   [1.0, 0.0, 0.0, 0.0,  0.0, 1.0, 0.0, 0.0,  0.0, 0.0, 1.0, 0.0,  0.0, 0.0, 0.0, 1.0]
estimator:                       # the tip-state filter between the tracker and the controllers
  sigma_p_mm: 0.05               # CHANGE: your tracker's position noise [mm, 1-sigma]
  sigma_theta_rad: 0.002         # CHANGE: and its orientation noise [rad, 1-sigma]
  latency: 0.0                   # CHANGE: [s] latency its stamps do not show (PLUS stamps on acquisition: 0)
  five_dof: false                # CHANGE: true for a single-coil 5-DOF sensor (with tracking.five_dof: true)
safety:
  pose_timeout: 0.15             # [s] no accepted tip pose for this long halts the insertion
  resume: manual                 # `pbn resume` continues once poses are fresh
slicer:
  port: 18945
