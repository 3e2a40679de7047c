# The seed paper's density-ratio x Bond-number study: Re = 300, rho_light = 1000 kg/m^3,
# g = 0.09 m/s^2, single cos mode of amplitude 0.05 H, 60 particles across (60 x 120),
# equal kinematic viscosities -- the base is the packaged case bo100_r5 (configs/rti_bo100_r5.yaml); the grid
# varies the density ratio and the Bond number (critical Bo = (2 pi)^2 = 39.5).
#
#   rti-taichi sweep configs/sweeps/density_bond.yaml --workers 4
#   rti-taichi sweep configs/sweeps/density_bond.yaml --engine dask --scheduler tcp://host:8786
name: density_bond
base_config: bo100_r5
base:
  resolution: {nx: 60}
  time: {t_end: 5.0}               # or until the spike tip is 2 dx above the bottom wall
  output:
    dir: renders/sweeps/density_bond
    every: 0.05
    snapshot_times: [1, 2, 3, 4, 5]
grid:
  case.density_ratio: [2, 5, 10, 100]
  case.bond: [50, 100]
