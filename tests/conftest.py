import os
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # as rti_taichi/__init__.py, before NumPy loads

import pytest

from rti_taichi.sph.runtime import init_taichi


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """All tests share one Taichi runtime (ti.init once per process)."""
    init_taichi()
    yield
