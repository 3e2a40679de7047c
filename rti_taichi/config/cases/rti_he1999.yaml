# He, Chen & Zhang (1999): Atwood 0.5, Re 256, periodic box 1x4
#
# The single-mode Rayleigh-Taylor benchmark of He, Chen & Zhang (1999), J. Comput. Phys.
# 152, 642-663, in the set-up of its reference table rti_taichi/analysis/data/he1999.csv (Lethe's
# example: box H x 4H, periodic left/right, no-slip bottom/top; interface
# y = 2H + 0.1 H cos(2 pi x / H), heavy fluid above; Atwood 0.5, i.e. rho 3:1; equal
# kinematic viscosity; Re = sqrt(g H^3)/nu = 256; no surface tension; t* = t sqrt(g/H)).
#
# In this code's units H = 1 m, g = 1 m/s^2, rho_light = 1 kg/m^3, so t* = t and y/H = y.
# Re here is rho_heavy sqrt(g H^3)/mu_heavy = sqrt(g H^3)/nu_heavy, and with equal
# kinematic viscosities (viscosity_ratio: null) nu_heavy = nu_light = nu: so Re = 256.
# t_end is the table's last time.  Compare: rti-taichi study he1999 (report.md, he1999.png).
name: rti_he1999
case:
  kind: rti
  width: 1.0
  height: 4.0
  gravity: 1.0
  rho_light: 1.0
  density_ratio: 3.0
  viscosity_ratio: null      # equal kinematic viscosity
  reynolds: 256
  bond: null                 # no interfacial tension
  sides: periodic
  interface: {mean: 2.0, amplitude: 0.1, shape: cos, mode: 1}
# 128 x 512 = 65536 particles (about 6 min on 2 cores).  At nx = 64 the bubble lags the
# table from t* = 1 (0.16 H at the end); at 96 and 128 the bubble stays within 0.02 H to
# the end and the spike up to t* = 3.5 / 3.25, then lags it (0.056 / 0.064 H at the end,
# robust in dt, PPE tolerance and shifting): within the issue's 0.02 of the table's
# height (4 H), i.e. 0.08 H; see README and tests/test_he1999.py.
resolution: {nx: 128}
time: {t_end: 4.98978}       # the last time of he1999.csv
solver:
  cfl: 0.4                   # validated at 0.4; the default 1.0 was studied on the
                             # benchmark only (benchmarks/step_tips.py, README)
  stop_at_wall: true         # the spike ends about 0.26 H above the bottom wall
output:
  every: 0.05
  # interfaces (interface_t<T>.csv) every 0.25 t* from 0 and at the end: the tip curves
  snapshot_times: [0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0,
                   3.25, 3.5, 3.75, 4.0, 4.25, 4.5, 4.75, 4.98978]
