"""The grid-solver reference of the He et al. (1999) case, from two Gerris runs:

    rti-taichi peer gerris rti_he1999 --level 6 -o PEER_L6     # ~1 min on 2 cores
    rti-taichi peer gerris rti_he1999 --level 7 -o PEER_L7     # ~5 min
    python benchmarks/he1999_gerris.py PEER_L6 PEER_L7 > rti_taichi/analysis/data/he1999_gerris.csv

writes, at every snapshot time of the case, the table's tips measured the table's way on
Gerris' interface (the 0.5 level of the volume fraction): the spike = lowest crossing
with x = H/2, the bubble = highest crossing with x = 0, in units of H, at both levels.
tests/test_he1999.py holds our solver to level 7 within the larger of 0.02 H and the
change between the two levels.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from rti_taichi.analysis.interface import read_interface_csv
from rti_taichi.app.studies.members import centreline_tips, tip_abscissae
from rti_taichi.config import load_config


def folder_tips(folder: Path) -> dict[float, tuple[float, float]]:
    cfg = load_config(folder / "config.yaml")
    xs, xb = tip_abscissae(cfg)
    return {t: centreline_tips(read_interface_csv(folder / f"interface_t{t:g}.csv"), xs, xb)
            for t in cfg.snapshot_times()}


def main(l6: Path, l7: Path) -> None:
    s6, s7 = json.loads((l6 / "summary.json").read_text()), \
        json.loads((l7 / "summary.json").read_text())
    a, b = folder_tips(l6), folder_tips(l7)
    width = load_config(l7 / "config.yaml").case.width
    print("# He, Chen & Zhang (1999) case (configs/rti_he1999.yaml) in the grid VOF solver "
          "Gerris, by rti-taichi peer gerris;")
    print(f"# {s7.get('gerris_version', '')}; level 6: {s6['wall_s']:.0f} s, "
          f"level 7: {s7['wall_s']:.0f} s wall. Made by benchmarks/he1999_gerris.py.")
    print("# Tips in units of H (the box width): spike = lowest 0.5-level crossing of x = H/2, "
          "bubble = highest of x = 0.")
    print("t_star,y_spike_L6,y_bubble_L6,y_spike_L7,y_bubble_L7")
    for t in sorted(set(a) & set(b)):
        print(f"{t:g},{a[t][0] / width:.6f},{a[t][1] / width:.6f},"
              f"{b[t][0] / width:.6f},{b[t][1] / width:.6f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
