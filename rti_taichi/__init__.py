"""rti-taichi: incompressible SPH for the two-phase Rayleigh-Taylor instability."""
import os as _os

# NumPy's OpenBLAS would otherwise keep a worker thread per core spinning between the
# dot products of the PPE's Krylov solver.  On vectors of 1e4-1e5 entries that buys
# nothing (100x200 benchmark: 97 ms per step with two BLAS threads, 100 ms with one) but
# it doubles the CPU time (188 -> 107 ms per step) and takes the core that Taichi's
# kernels and the other members of a sweep need.  Set before NumPy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

# The one version number: pyproject.toml reads it at build time ([tool.setuptools.dynamic]),
# ``rti-taichi --version`` prints it.
__version__ = "0.2.0"
