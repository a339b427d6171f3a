"""Actuator drivers for the real rig: the `ActuatorDriver` API, the driver's own thread
(`DriverWorker`), the last-line limits, the generic driver node, and an example serial driver
with a simulated device (`fake_rig`) to test it against. The simulation's own driver is
`pbn_sim.sim_driver.SimDriver`."""
