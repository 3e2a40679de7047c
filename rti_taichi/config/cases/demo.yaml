# Classroom demo: density ratio 3, Re 300, Bo 100 at 36x72, a mushroom in under a minute
#
# Classroom demo: a coarse two-phase Rayleigh-Taylor run that finishes in well under a
# minute on a 2-core laptop (`rti-taichi demo`).  Dimensionless numbers as a study of
# Shadloo et al. (2011): density ratio 3, Re 300, Bo 100, in the benchmark's units
# (H = 1 m, g = 1 m/s^2, rho_light = 1 kg/m^3: t* = t).  The interface is a cosine with
# its lowest point (the spike seed) in the middle of the box, so the mushroom forms at
# the centre; the run stops by itself when the spike tip is 2 dx above the bottom wall
# (around t* = 4; t_end is a backstop).  `rti-taichi demo` runs this configuration (it is
# embedded as rti_taichi.app.demo.DEMO_CONFIG; a test keeps the two equal) and adds a GIF and
# a still.
name: demo
case:
  kind: rti
  width: 1.0
  height: 2.0
  gravity: 1.0
  rho_light: 1.0
  density_ratio: 3.0
  viscosity_ratio: 3.0
  reynolds: 300.0
  bond: 100.0
  interface:
    mean: 1.0
    amplitude: 0.08
    shape: cos
    mode: 1
resolution:
  nx: 36
time:
  t_end: 5.0
solver:
  cfl: 0.4                   # validated at 0.4; the default 1.0 was studied on the
                             # benchmark only (benchmarks/step_tips.py, README)
  stop_at_wall: true
output:
  every: 0.05
  snapshot_times: []
  checkpoint_every: 10.0
  frame_height: 480
  right_field: pressure
  progress: true
