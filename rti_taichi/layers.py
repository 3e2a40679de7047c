"""The import contract of the package's layers, and a check of it that can fail.

    python -m rti_taichi.layers          # prints the layers; exit 1 on a violation

Layers, lowest first; a module may import its own layer and the ones below it, never one
above (README, "Architecture"):

    config    the one defaults file, YAML loading, bounds, the packaged cases
    io        atomic writes, run folders, checkpoints, the writer thread, video, VTK
    linalg    the PPE's linear algebra: sparsified AMG hierarchy, V-cycle, PCG
    sph       Taichi SPH primitives: kernel, particles, neighbours, MBT ghosts, operators
              (and their NumPy twins, Taichi-free)
    isph      the method: viscosity, surface tension, shifting, the PPE, the time step,
              the cases' initial states, diagnostics
    analysis  linear theory, interface extraction, the growth fit
    render    the offscreen renderer
    app       command line, run loop, demo, sweeps, studies, figures

Taichi may be imported only in :data:`TAICHI_LAYERS` (and there not by the modules of
:data:`TAICHI_FREE`, which analysis and rendering use without starting Taichi); the
layers of :data:`NO_TAICHI` may not even import a module of a Taichi layer, other than
those of :data:`TAICHI_FREE`.

The check reads the source (``ast``), not the imported modules, so it sees imports inside
functions too and needs neither Taichi nor a run.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = "rti_taichi"
LAYERS = ("config", "io", "linalg", "sph", "isph", "analysis", "render", "app")
TAICHI_LAYERS = ("sph", "isph", "render")
# modules of the Taichi layers that must stay importable without Taichi
TAICHI_FREE = ("sph.twins", "sph.colour_grid")
# layers that never start Taichi, not even through a module of a Taichi layer
NO_TAICHI = ("config", "io", "linalg", "analysis")
# top-level modules outside the layers: the package marker, the entry point, this check
OUTSIDE = ("__init__", "__main__", "layers")


def _module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(tree: ast.AST, module: str, is_package: bool, modules: set[str]):
    """(line, imported module) for every import; ``from M import n`` gives M, and M.n
    too where that is a module of the package (``modules``)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module or ""
            else:
                here = [PACKAGE] + (module.split(".") if module else [])
                if not is_package:
                    here = here[:-1]
                up = here[: len(here) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            yield node.lineno, base
            for a in node.names:
                if f"{base}.{a.name}" in modules:
                    yield node.lineno, f"{base}.{a.name}"


def _taichi_free(target: str) -> bool:
    """Is ``target`` (below the package) one of the Taichi-free modules, or a name in
    one (``sph.twins.w_numpy``)?"""
    return any(target == m or target.startswith(m + ".") for m in TAICHI_FREE) \
        or target in TAICHI_LAYERS  # (the bare subpackage: its __init__ is empty)


def layer_of(module: str) -> str | None:
    first = module.split(".")[0]
    return first if first in LAYERS else None


def check(root: Path | None = None) -> list[str]:
    """Every violation of the contract in the package at ``root`` (default: this one)."""
    root = Path(root) if root else Path(__file__).resolve().parent
    problems = []
    modules = {f"{PACKAGE}.{_module_name(root, p)}".rstrip(".") for p in root.rglob("*.py")}
    for path in sorted(root.rglob("*.py")):
        module = _module_name(root, path)
        if module in OUTSIDE or module == "":
            continue
        layer = layer_of(module)
        where = f"{PACKAGE}/{path.relative_to(root)}"
        if layer is None:
            problems.append(f"{where}: not in a layer (layers: {', '.join(LAYERS)})")
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for line, name in _imports(tree, module, path.name == "__init__.py", modules):
            top = name.split(".")[0]
            if top == "taichi" and (layer not in TAICHI_LAYERS or module in TAICHI_FREE):
                problems.append(f"{where}:{line}: imports taichi, which only "
                                f"{', '.join(TAICHI_LAYERS)} may (and not {module})"
                                if module in TAICHI_FREE else
                                f"{where}:{line}: imports taichi outside the layers "
                                f"{', '.join(TAICHI_LAYERS)}")
            if top != PACKAGE:
                continue
            target = name[len(PACKAGE) + 1:]
            other = layer_of(target)
            if other is None:
                if target.split(".")[0] not in OUTSIDE and target:
                    continue  # a name, not a module (e.g. `from .x import y` as x.y)
                if target in ("", "__init__"):
                    continue
                problems.append(f"{where}:{line}: imports {name}, outside the layers")
                continue
            if LAYERS.index(other) > LAYERS.index(layer):
                problems.append(f"{where}:{line}: {layer} imports {name}, a higher layer "
                                f"({other})")
            free = layer in NO_TAICHI or module in TAICHI_FREE
            if free and other in TAICHI_LAYERS and not _taichi_free(target):
                problems.append(f"{where}:{line}: {module} must stay Taichi-free but "
                                f"imports {name} (a Taichi module)")
    return problems


def main(argv: list[str] | None = None) -> int:
    root = Path(argv[0]) if argv else None
    print("layers, lowest first: " + " < ".join(LAYERS))
    print("Taichi only in: " + ", ".join(TAICHI_LAYERS)
          + f" (not in {', '.join(TAICHI_FREE)})")
    problems = check(root)
    for p in problems:
        print(p)
    print(f"{len(problems)} violation{'s' if len(problems) != 1 else ''}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
