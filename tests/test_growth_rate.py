"""Issue 4, acceptance 2: the linear stage against the exact viscous theory.

A small perturbation (a0 = 0.01 H) at 60 x 120, in a box periodic in x (the set-up of the
theory: with the benchmark's side walls a sine is not an eigenmode of the box -- it is
mostly the modes of wavelength 2H and 2H/3 -- and the walls' no-slip layers add drag).
The first Fourier mode of the interface (diagnostics ``colour_mode_amplitude``, from the
smoothed colour) is fitted with a0 cosh(n t) by ``rti-taichi analyze`` (window: a from
a0 to min(3 a0, 0.5/k)) and compared with the same fit, on the same rows, of the exact
linear solution from rest (theory.interface_amplitude: transient included; the
normal-mode rate itself is 5-8 % below such a fit even on the exact curve).

Measured ratios, 60 x 120 / 100 x 200 (lattice layout, full viscous stress): 0.989 /
0.995 (density ratio 1.8, Re 420, no tension), 1.000 / 1.003 (ratio 2, Re 300, Bo 100),
0.995 / 1.004 (ratio 5); largest gap between the curves on the window 2.8 / 1.1 %,
0.7 / 0.5 %, 1.0 / 0.7 %.  The heavy-particle sum (diagnostics ``mode_amplitude``, which
the fit read before) gives 0.971 / 0.988, 0.994 / 1.002, 0.989 / 1.002 on the same runs,
gaps up to 5.2 %: each heavy particle counts as dx^2 there, and the shifting crowds them
(without shifting the benchmark reads 0.990 and 0.989).  The issue's 10 % is
tightened to 5 % on the rate (every case is within 1.1 % at 60 and 0.6 % at 100) and the
curves must agree within 7.5 % (the worst case, 2.8 %, falls to 1.1 % at 100 x 200).
Against Chandrasekhar's normal-mode rate the same runs read 1.043, 1.076, 1.056 -- the
fit's start-up bias, not the solver.  With the viscous force div(mu grad v) alone
(solver.viscous_stress: laplacian, the earlier releases) the ratio-5 case reads 1.017 /
1.018, not converging to 1 with resolution (gaps 2.6 / 2.9 %; the full stress: 0.995 /
1.004).
The benchmark case runs in the fast suite (about 6 s); the two Bo = 100 cases are slow.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, RTI_TAICHI_THREADS=os.environ.get("RTI_TAICHI_THREADS", "1"))


def measured_ratio(tmp_path, config, t_end, sides="periodic"):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "rti_taichi", "run", "--quiet", "--no-render", "-o",
            str(out), "--set", "case.interface.amplitude=0.01", "--set", f"time.t_end={t_end}",
            "--set", f"case.sides={sides}"]
    if config:
        args.insert(4, str(ROOT / "configs" / config))
    res = subprocess.run(args, capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "analyze", str(out)],
                         capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    a = json.loads((out / "analysis.json").read_text())
    assert a["fit"]["points"] >= 10            # a real exponential stage, not two points
    return a["ratio_to_initial_value"], a


def test_benchmark_linear_growth_matches_viscous_theory(tmp_path):
    ratio, a = measured_ratio(tmp_path, None, 2.5)
    assert a["amplitude_column"] == "colour_mode_amplitude"
    assert abs(ratio - 1.0) <= 0.05, a
    assert a["max_curve_deviation"] <= 0.075, a


def test_benchmark_with_side_walls_grows_as_the_free_slip_box(tmp_path):
    """The paper's box (no-slip side walls): the sine is 72 % the wavelength-2H mode and
    26 % the 2H/3 one, so the fit reads only 0.960 of the k = 2 pi normal mode -- and 1.013
    of the free-slip box's exact curve (curves within 3.0 %).  Same bounds as above; what
    the reference leaves out, the walls' no-slip layers, shows as they are resolved (0.981
    at 100 x 200, curves within 3.5 %) and is larger for slower modes (the Bo = 100 pair
    with walls: 0.960 / 0.970, at 100 x 200 0.909 / 0.935), which is why the other tests
    use the periodic box."""
    ratio, a = measured_ratio(tmp_path, None, 2.5, sides="walls")
    assert abs(ratio - 1.0) <= 0.05, a
    assert a["max_curve_deviation"] <= 0.075, a
    # the plain normal-mode comparison would mislead: 5.3 % below the like-for-like one
    assert a["ratio_to_viscous"] < ratio - 0.04, a


@pytest.mark.slow
@pytest.mark.parametrize("config", ["rti_bo100_r2.yaml", "rti_bo100_r5.yaml"])
def test_bond100_linear_growth_matches_viscous_theory(tmp_path, config):
    ratio, a = measured_ratio(tmp_path, config, 3.0)
    assert abs(ratio - 1.0) <= 0.05, a
    assert a["max_curve_deviation"] <= 0.075, a


def test_initial_value_comparison_is_like_for_like():
    """The comparison itself, on synthetic curves: the exact curve gives ratio 1, a curve
    running 4 % faster gives 1.04, and a stable mode (Bo 20 < (2 pi)^2) gives NaN rather
    than an error."""
    import math

    import numpy as np

    from rti_taichi.analysis.growth import compare_with_initial_value, fit_growth, reference_curve
    from rti_taichi.config import load_config

    cfg = load_config(overrides=["case.sides=periodic"])
    k = 2 * math.pi
    t = np.arange(0.0, 2.5, 0.05)
    exact = reference_curve(cfg, t, 0.0125)
    for speed in (1.0, 1.04):
        a = reference_curve(cfg, speed * t, 0.0125)
        iv = compare_with_initial_value(cfg, t, a, fit_growth(t, a, k), k)
        assert abs(iv["ratio"] - speed) < 2e-3, iv
    assert compare_with_initial_value(cfg, t, exact, fit_growth(t, exact, k), k)[
        "max_curve_deviation"] < 1e-12
    stable = load_config(overrides=["case.sides=periodic", "case.bond=20"])
    a = 0.0125 * np.cosh(0.3 * t)      # a run that grows a little where theory says none
    fit = fit_growth(t, a, k)
    assert math.isnan(compare_with_initial_value(stable, t, a, fit, k)["ratio"])


def test_stable_box_modes_are_left_out_of_the_exact_curve_up_to_a_share():
    """A sine between walls with surface tension (Bo = 100, ratio 3): the box modes j >= 5
    are stable (2.0 % of the interface); the exact curve leaves them out and says so; at
    Bo = 42 (j = 3 stable too, 28 %) there is no curve, and the reason is given."""
    import math

    import numpy as np
    import pytest

    from rti_taichi.analysis.growth import (STABLE_SHARE_MAX, reference_curve, stable_share,
                                            wall_modes)
    from rti_taichi.config import load_config

    cfg = load_config(overrides=["case.density_ratio=3", "case.bond=100"])
    share = stable_share(cfg)
    assert share == pytest.approx(0.0199, abs=5e-4) and share <= STABLE_SHARE_MAX
    t = np.linspace(0.0, 2.0, 9)
    a = reference_curve(cfg, t, 1.0)
    assert np.all(np.isfinite(a)) and a[-1] > a[0]
    # at t = 0 the curve is the unstable modes' share of the interface
    kept = abs(sum(w for k, w in wall_modes(cfg) if k < 5 * math.pi))
    assert a[0] == pytest.approx(kept, rel=1e-6)
    assert stable_share(load_config(overrides=["case.density_ratio=3"])) == 0.0
    steep = load_config(overrides=["case.density_ratio=3", "case.bond=42"])
    with pytest.raises(ValueError, match="stable in linear theory carry"):
        reference_curve(steep, t, 1.0)


def test_wall_modes_of_the_benchmark_sine():
    """sin(2 pi x) on [0, 1] between walls: odd cosines only, shares 64 / ((4 - j^2) pi)^2
    (72.05 % j = 1, 25.94 % j = 3), summing to the whole mode."""
    import math

    from rti_taichi.analysis.growth import wall_modes
    from rti_taichi.config import load_config

    modes = wall_modes(load_config())
    js = [round(k / math.pi) for k, _ in modes]
    assert js[:3] == [1, 3, 5] and all(j % 2 == 1 for j in js)
    for (k, w), j in zip(modes[:3], js):
        # (renormalised after the shares below 1e-4 are dropped: 3e-4 of the mode in all)
        assert abs(abs(w) - 64 / ((4 - j * j) * math.pi) ** 2) < 5e-4
    assert abs(abs(sum(w for _, w in modes)) - 1.0) < 1e-12
    assert wall_modes(load_config(overrides=["case.sides=periodic"])) == [(2 * math.pi, 1 + 0j)]


def _fake_run(folder, amplitudes, cfg_overrides=()):
    """A run folder with only what analyze reads: config.yaml and diagnostics.csv."""
    from rti_taichi.config import load_config

    folder.mkdir()
    cfg = load_config(overrides=list(cfg_overrides))
    (folder / "config.yaml").write_text(cfg.to_yaml())
    unit = cfg.derived().time_unit
    lines = ["t_star,t,mode_amplitude"]
    lines += [f"{0.1 * i:g},{0.1 * i * unit!r},{a!r}" for i, a in enumerate(amplitudes)]
    (folder / "diagnostics.csv").write_text("\n".join(lines) + "\n")
    return folder


def _strict_json(path):
    def refuse(name):
        raise ValueError(f"{path}: {name} is not JSON")
    return json.loads(Path(path).read_text(), parse_constant=refuse)


def test_analyze_says_why_it_cannot_fit(tmp_path):
    """A run whose amplitude leaves the linear window at once: exit 0, one line saying
    why, and analysis.json strict JSON with null for the numbers it could not compute."""
    run = _fake_run(tmp_path / "run", [0.01, 0.2, 0.4, 0.8, 1.6, 3.2])
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "analyze", str(run)],
                         capture_output=True, text=True, env=ENV, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    first = res.stdout.splitlines()[0]
    assert first.startswith("no growth rate fitted: 1 row(s) in the fit window before the "
                            "amplitude passes min(3 a0, 0.5/k)"), res.stdout
    assert "theory (viscous) 1.145 1/s" in first
    a = _strict_json(run / "analysis.json")
    assert a["measured_n"] is None and a["ratio_to_viscous"] is None
    assert a["ratio_to_initial_value"] is None and a["fit"]["n"] is None
    assert a["theory_viscous_n"] > 0 and a["fit_error"].startswith("1 row(s)")
    assert (run / "growth.png").is_file()


def test_analyze_of_a_stable_mode_writes_strict_json(tmp_path):
    """Bo 20 < (2 pi)^2: theory rate 0, so no ratio (null) and the reason; the fit works."""
    run = _fake_run(tmp_path / "run", [0.0125 * (1 + 0.001 * i) for i in range(20)],
                    ["case.bond=20"])
    res = subprocess.run([sys.executable, "-m", "rti_taichi", "analyze", str(run)],
                         capture_output=True, text=True, env=ENV, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    a = _strict_json(run / "analysis.json")
    assert a["measured_n"] is not None and a["theory_viscous_n"] == 0.0
    assert a["ratio_to_viscous"] is None and "stable mode" in a["theory_error"]
    assert "no comparison with the exact initial-value curve: a stable mode" in res.stdout


def test_fit_growth_says_why():
    import math

    import numpy as np

    from rti_taichi.analysis.growth import FIT_MIN_POINTS, fit_growth

    t = np.arange(0.0, 1.0, 0.1)
    assert "not positive" in fit_growth(t, np.zeros_like(t), 6.28)["why"]
    # a flat start read as 3e-17 m (the lattice rounded a sub-spacing mode away): no fit
    # of rounding grown 1e10 times
    flat = fit_growth(t, 3e-17 * np.cosh(30 * t), 6.28)
    assert math.isnan(flat["n"]) and "rounding, not a mode" in flat["why"]
    short = fit_growth(t[:FIT_MIN_POINTS - 1], 0.01 * np.cosh(t[:FIT_MIN_POINTS - 1]), 6.28)
    assert math.isnan(short["n"]) and "before the run ends" in short["why"]
    blown = 0.01 * np.cosh(t)
    blown[3] = np.nan
    assert "a non-finite value at t = 0.3 s" in fit_growth(t, blown, 6.28)["why"]
    i = np.arange(20)
    decaying = fit_growth(0.1 * i, 0.0125 * (1 - 0.01 * i), 6.28)   # (curve_fit gives up)
    assert math.isnan(decaying["n"]) and "does not grow over the window" in decaying["why"]
    ok = fit_growth(t, 0.01 * np.cosh(1.3 * t), 6.28)
    assert ok["n"] == pytest.approx(1.3, rel=1e-9) and "why" not in ok


def test_json_ready_is_strict():
    import math

    import numpy as np

    from rti_taichi.io.output import json_ready

    obj = {"a": math.nan, "b": [1.0, math.inf, np.float64(-math.inf)], "c": np.float32(2.5),
           "d": np.array([1, 2]), "e": (np.int64(3), None, "x"), "f": True}
    assert json.loads(json.dumps(json_ready(obj), allow_nan=False)) == \
        {"a": None, "b": [1.0, None, None], "c": 2.5, "d": [1, 2], "e": [3, None, "x"],
         "f": True}


def test_one_growth_fit_and_one_theory_rate_function():
    """Issue "one home for every formula": the package fits growth only in
    analysis/growth.py (curve_fit / polyfit nowhere else) and maps a case to its theory
    rates only there (theory_rates); analyze, the sweep table and the studies call it."""
    import ast

    package = ROOT / "rti_taichi"
    fitters, theory_defs, callers = [], [], set()
    for path in sorted(package.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        rel = path.relative_to(package).as_posix()
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "polyfit" \
                    or isinstance(node, ast.Name) and node.id == "curve_fit":
                fitters.append(rel)
            if isinstance(node, ast.FunctionDef) and node.name == "theory_rates":
                theory_defs.append(rel)
            if isinstance(node, ast.ImportFrom) and node.module \
                    and node.module.endswith("analysis.growth"):
                callers.add(rel.split("/")[0] + "/" + rel.split("/")[1])
    assert set(fitters) == {"analysis/growth.py"}, fitters
    assert theory_defs == ["analysis/growth.py"], theory_defs
    assert {"app/sweep", "app/studies", "app/cli.py"} <= callers, callers
