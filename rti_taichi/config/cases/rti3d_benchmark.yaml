# The 3-D benchmark (issue 17): ratio 1.8, Re 420, no-slip box 1x1x2, cos-cos mode
#
# The seed paper's benchmark in a box x, y in [0, H], z in [0, 2H] (H = 1 m, g = 1 m/s^2
# in -z, no-slip walls on all six faces): rho_h/rho_l = 1.8, equal kinematic viscosity,
# Re = rho_h sqrt(g H^3)/mu_h = 420, no surface tension, interface
# z = 1 - 0.05 cos(2 pi x) cos(2 pi y): a spike at the centre and at the corners, bubbles
# at the mid-points of the side walls.  It is an eigenmode of the free-slip box,
# |k| = 2 pi sqrt(2) / H.  32 x 32 x 64 particles (65 k).
name: rti3d_benchmark
case:
  kind: rti
  dim: 3
  width: 1.0
  depth: 1.0
  height: 2.0
  gravity: 1.0
  density_ratio: 1.8
  viscosity_ratio: null      # equal kinematic viscosity in both phases
  reynolds: 420
  bond: null                 # no surface tension
  sides: walls
  interface: {mean: 1.0, amplitude: 0.05, shape: product, mode: 1}
resolution: {nx: 32}
time: {t_end: 4.0}
solver:
  cfl: 0.4                   # validated at 0.4; the default 1.0 was studied on the
                             # benchmark only (benchmarks/step_tips.py, README)
