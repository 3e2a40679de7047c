# The seed paper's density-ratio study (section V): ratio 100, Re 300, Bo 100
#
# The seed paper's density-ratio study (section V, Figs. 3-5): Re = 300, Bo = 100,
# rho_light = 1000 kg/m^3, g = 0.09 m/s^2 (t* = 0.3 t), single mode, spike at the centre.
name: rti_bo100_r100
case:
  kind: rti
  gravity: 0.09
  rho_light: 1000.0
  density_ratio: 100
  viscosity_ratio: null      # equal kinematic viscosity in both phases
  reynolds: 300
  bond: 100
  interface: {mean: 1.0, amplitude: 0.05, shape: cos}
resolution: {nx: 60}
time: {t_end: 5.0}           # or until the spike tip is 2 dx above the bottom wall
solver:
  cfl: 0.4                   # validated at 0.4; the default 1.0 was studied on the
                             # benchmark only (benchmarks/step_tips.py, README)
