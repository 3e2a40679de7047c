"""rti-taichi: incompressible SPH for the two-phase Rayleigh-Taylor instability."""
def _no_source_for_the_import_frame() -> None:
    """Tell ``inspect`` once that the import machinery's frame has no module and no
    source, which it finds out by itself only after a walk over all of ``sys.modules``
    -- each time it is asked.  Taichi 1.7 asks at every ``@ti.kernel`` and ``@ti.func``
    defined at module level: to see whether the function is defined in a class, it reads
    the statement of a caller's frame, ``inspect.getframeinfo``, three frames up -- one
    too far, in importlib's frozen ``_call_with_frames_removed``; the answer is "no" (no
    source: not in a class), after that walk.  185 such decorators (115 of Taichi's own
    and 70 of this package's) cost 0.10-0.13 s of every start-up, measured with
    ``benchmarks/startup_ab.py`` (benchmarks/HISTORY.md).  The answer stays the same: for
    a file that no module has, ``inspect.getmodule`` returns None with or without the
    walk.  Set before Taichi is first imported, which is why it lives here."""
    import importlib._bootstrap
    import inspect

    name = importlib._bootstrap._call_with_frames_removed.__code__.co_filename
    if name.startswith("<") and name.endswith(">"):   # frozen: no file, no module
        inspect.modulesbyfile.setdefault(name, "")   # sys.modules.get("") is None


_no_source_for_the_import_frame()

# The one version number: pyproject.toml reads it at build time ([tool.setuptools.dynamic]),
# ``rti-taichi --version`` prints it.
__version__ = "0.2.0"

# The Python API (rti_taichi/app/api.py), loaded on first use: ``import rti_taichi``
# stays light (no NumPy, no Taichi) for the command line's start-up.
_API = {"load_case": "rti_taichi.app.api", "run": "rti_taichi.app.api",
        "load_run": "rti_taichi.app.api", "RunResult": "rti_taichi.app.api",
        "ConfigError": "rti_taichi.config", "RunFolderError": "rti_taichi.io.runfolder",
        "DataError": "rti_taichi.io.output"}
__all__ = ["__version__", *_API]


def __getattr__(name):
    if name in _API:
        import importlib
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value   # once: later lookups are plain attributes
        return value
    raise AttributeError(f"module 'rti_taichi' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API))
