"""``rti-taichi run --dry-run``: the derived quantities, the first time step and its
limit, and the estimate of what the run will allocate and write (config's
resource_estimate), in 2-D and 3-D."""
from __future__ import annotations

from ..config import Config
from ..isph import timestep
from . import schedule



def dry_run_report(cfg: Config) -> str:
    """Derived quantities, the first time step and its limit, a memory estimate."""
    from ..config import resource_estimate
    d = cfg.derived()
    s = cfg.solver
    # as Simulation.choose_dt at rest (no speed yet, gravity the only acceleration):
    # equal steps that land on the first output time
    o = cfg.output
    first_stop = min([o.every, o.checkpoint_every, cfg.time.t_end]
                     + [t for t in cfg.snapshot_times() if t > schedule.MERGE]) * d.time_unit
    dt_alone, name, _ = timestep.choose(d, s, 0.0, d.gravity, 0.0)
    dt_first, _, _ = timestep.choose(d, s, 0.0, d.gravity, first_stop)
    n_sub = max(1, round(first_stop / dt_first))
    landing = (f"; {n_sub} equal step{'s' if n_sub > 1 else ''} to the first output at "
               f"t* = {first_stop / d.time_unit:g}"
               if dt_first < dt_alone * (1 - 1e-12) else "")
    k = timestep.viscous_substeps(d, s, dt_first)
    if k > 1:
        landing += f"; {k} viscous sub-steps"
    shape = None
    if d.dim == 3:   # (the config layer knows the 2-D layout only; the 3-D one is here)
        from ..render.frame3d import frame_shape
        shape = frame_shape(d.lengths, cfg.output.frame_height)
    est = resource_estimate(cfg, shape)
    fh, fw = est["frame_shape"]
    # a particle's volume is dx^dim: its mass per unit length in 2-D, a mass in 3-D
    volume, mass_unit = d.dx ** d.dim, ("kg/m" if d.dim == 2 else "kg")
    lines = [
        f"particles      {d.n_particles} ({' x '.join(str(n) for n in d.counts)}), "
        f"dx = {d.dx:.5g} m, h = {d.h:.5g} m",
        f"layout         {d.layout}" + ("" if cfg.case.layout != "auto" else
                                        " (auto: the layout this kind was validated on)"
                                        if d.dim == 2 else " (auto: the 3-D layout of this kind)"),
        f"densities      rho_light = {d.rho_light:g}, rho_heavy = {d.rho_heavy:g} kg/m^3",
        f"masses         light {d.rho_light * volume:.5g}, heavy {d.rho_heavy * volume:.5g} "
        f"{mass_unit}",
        f"viscosities    mu_light = {d.mu_light:.5g}, mu_heavy = {d.mu_heavy:.5g} Pa s",
        f"tension        sigma = {d.sigma:.5g} N/m",
        f"time unit      {d.time_unit:.5g} s per t*",
        f"first dt       {dt_first:.4g} s = {dt_first / d.time_unit:.4g} t* (limited by "
        f"{name}{landing})",
        f"memory         about {est['memory_bytes'] / 1e6:.0f} MB of particle data and "
        f"frame buffers ({est['neighbour_slots']} neighbour slots per particle; + about "
        f"0.2 GB for the Taichi runtime)",
        f"outputs        {est['diagnostics_rows']} diagnostics rows, {est['frames']} frames "
        f"({fw} x {fh} px), {est['snapshots']} snapshots, {est['checkpoints']} "
        f"checkpoints; about {est['disk_bytes'] / 1e6:.0f} MB on disk",
    ]
    return "\n".join(lines)
