"""The case file that a command's CASE argument means (``rti-taichi run CASE``, ``peer
gerris CASE``, ``rti_taichi.load_case``): its own module, so that the Python API reads
it without the command line's module, which sets the BLAS thread variables for the
processes it runs (app/cli.py)."""
from __future__ import annotations

import difflib
from pathlib import Path

from ..config import ConfigError, packaged
from ..io.runfolder import expand_user


def case_file(arg: str | None) -> str | Path | None:
    """The case file that ``rti-taichi run ARG`` means: ARG itself if it is a file, else
    the packaged case of that name (``benchmark``, ``rti_benchmark.yaml``); neither is a
    ConfigError naming both, with the nearest case name."""
    if arg is None or expand_user(arg).is_file():
        return arg
    try:
        return packaged.path(arg)
    except KeyError:
        pass
    shown = arg if arg.isprintable() and len(arg) <= 80 else repr(arg[:60]) + "..."
    near = difflib.get_close_matches(packaged.case_name(Path(arg).name), packaged.names(),
                                     n=1)
    hint = (f"did you mean {near[0]!r}? rti-taichi cases lists them" if near
            else f"packaged cases: {', '.join(packaged.names())}")
    raise ConfigError("", f"config file not found: {shown}, and no packaged case has "
                          f"that name ({hint})")
