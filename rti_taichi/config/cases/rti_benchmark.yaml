# The seed paper's benchmark (section IV, Fig. 1): ratio 1.8, Re 420, no-slip box 1x2
#
# The benchmark of the seed paper (section IV, Fig. 1): Re = 420, rho2/rho1 = 1.8,
# mu2/mu1 = 1.8, y = 1 - 0.15 sin(2 pi x), to t* = 5.  This is also the embedded default.
name: rti_benchmark
resolution: {nx: 60}
