"""Cell-linked-list neighbour search with a bounded neighbour table.

Cells of size 3h (the kernel support) cover the box plus a margin of 3h for the ghosts.
Particles are counted per cell in parallel, then placed in index order by a serial pass,
so every neighbour list comes out in the same order on every run (bit-reproducible sums).
"""

import math

import taichi as ti

from .particles import ParticleState


class NeighbourOverflow(RuntimeError):
    pass


@ti.data_oriented
class NeighbourGrid:
    def __init__(self, st: ParticleState, width: float, height: float, reach: float):
        self.reach = float(reach)
        self.origin = -self.reach
        self.ncx = int(math.ceil((width + 2 * reach) / reach)) + 1
        self.ncy = int(math.ceil((height + 2 * reach) / reach)) + 1
        ncell = self.ncx * self.ncy
        self.cell_count = ti.field(ti.i32, ncell)
        self.cell_start = ti.field(ti.i32, ncell + 1)
        self.cell_fill = ti.field(ti.i32, ncell)
        self.cell_list = ti.field(ti.i32, st.cap)
        self.pcell = ti.field(ti.i32, st.cap)
        self.st = st

    @ti.func
    def cell_of(self, x: ti.math.vec2) -> ti.math.ivec2:
        cx = ti.cast(ti.floor((x[0] - self.origin) / self.reach), ti.i32)
        cy = ti.cast(ti.floor((x[1] - self.origin) / self.reach), ti.i32)
        return ti.Vector([ti.min(ti.max(cx, 0), self.ncx - 1),
                          ti.min(ti.max(cy, 0), self.ncy - 1)])

    @ti.kernel
    def _build(self, st: ti.template()) -> ti.i32:
        ntot = st.n_fluid + st.n_ghost[None]
        for c in self.cell_count:
            self.cell_count[c] = 0
            self.cell_fill[c] = 0
        for i in range(ntot):
            c2 = self.cell_of(st.x[i])
            c = c2[1] * self.ncx + c2[0]
            self.pcell[i] = c
            ti.atomic_add(self.cell_count[c], 1)
        ti.loop_config(serialize=True)
        for c in range(self.ncx * self.ncy + 1):
            if c == 0:
                self.cell_start[0] = 0
            else:
                self.cell_start[c] = self.cell_start[c - 1] + self.cell_count[c - 1]
        ti.loop_config(serialize=True)
        for i in range(ntot):
            c = self.pcell[i]
            self.cell_list[self.cell_start[c] + self.cell_fill[c]] = i
            self.cell_fill[c] += 1
        r2 = self.reach * self.reach
        st.nbr_overflow[None] = 0
        for i in range(st.n_fluid):
            xi = st.x[i]
            ci = self.cell_of(xi)
            cnt = 0
            for dy in ti.static(range(-1, 2)):
                for dx in ti.static(range(-1, 2)):
                    cx = ci[0] + dx
                    cy = ci[1] + dy
                    if 0 <= cx < self.ncx and 0 <= cy < self.ncy:
                        c = cy * self.ncx + cx
                        for k in range(self.cell_start[c], self.cell_start[c + 1]):
                            j = self.cell_list[k]
                            if j != i and (st.x[j] - xi).norm_sqr() < r2:
                                if cnt < st.nbr_cap:
                                    st.nbr[i, cnt] = j
                                cnt += 1
            st.n_nbr[i] = ti.min(cnt, st.nbr_cap)
            ti.atomic_max(st.nbr_overflow[None], cnt)
        return st.nbr_overflow[None]

    def build(self) -> int:
        """Fill the neighbour table; raise if any particle has more than the capacity."""
        worst = self._build(self.st)
        if worst > self.st.nbr_cap:
            raise NeighbourOverflow(
                f"a particle has {worst} neighbours, more than the table's capacity "
                f"{self.st.nbr_cap}; raise solver.neighbour_capacity")
        return worst
