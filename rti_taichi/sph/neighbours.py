"""Cell-linked-list neighbour search with a bounded neighbour table.

Cells of size 1.5h (half the kernel support, :data:`CELLS_PER_REACH`) cover the box plus
a margin of 3h for the ghosts.
Particles are counted per cell in parallel, then placed in index order by a serial pass,
so every neighbour list comes out in the same order on every run (bit-reproducible sums).
"""

import math

import taichi as ti

from .particles import ParticleState, zero_fields


class NeighbourOverflow(RuntimeError):
    pass


# Cells per kernel support: cells of reach / CELLS_PER_REACH, so a particle's candidates
# are the (2 C + 1)^2 cells around its own.  With C = 2 that is 5 x 5 cells of 1.5h, an
# area of 56 h^2 searched for the ~28 neighbours within 3h, against 81 h^2 with cells of
# 3h (3 x 3); a row of the stencil is one contiguous range of the cell-sorted list.
CELLS_PER_REACH = 2


def _shape(width: float, height: float, reach: float) -> tuple[int, int, float]:
    """(cells across, cells up, reach (m)): a grid's size, and every number about it
    that its kernel compiles in as a constant (the cells cover the box plus a margin of
    one reach for the ghosts)."""
    reach = float(reach)
    cell = reach / CELLS_PER_REACH
    return (int(math.ceil((width + 2 * reach) / cell)) + 1,
            int(math.ceil((height + 2 * reach) / cell)) + 1, reach)


@ti.data_oriented
class NeighbourGrid:
    def __new__(cls, st: ParticleState, width: float, height: float, reach: float):
        # the grid that an earlier simulation on the same (pooled) state closed, when
        # the box is the same: its kernel is found compiled (see particles._IdlePool)
        shape = _shape(width, height, reach)
        self = st._idle_grids.pop(shape, None)
        if self is None:
            self = super().__new__(cls)
            self._tree = None
        self._shape = shape
        return self

    def __init__(self, st: ParticleState, width: float, height: float, reach: float):
        if self._tree is not None:  # from the pool: back to the state of new fields
            zero_fields(self)
            return
        self.ncx, self.ncy, self.reach = self._shape
        self.cell = self.reach / CELLS_PER_REACH
        self.origin = -self.reach
        ncell = self.ncx * self.ncy
        # a tree of its own, freed by destroy() (see ParticleState)
        fb = ti.FieldsBuilder()
        sizes = (ncell, ncell + 1, ncell, st.cap, st.cap)
        self._fields = [ti.field(ti.i32) for _ in sizes]
        for field, size in zip(self._fields, sizes):
            fb.dense(ti.i, size).place(field)
        self.cell_count, self.cell_start, self.cell_fill, self.cell_list, self.pcell = \
            self._fields
        self.nbytes = 4 * sum(sizes)
        self._tree = fb.finalize()
        zero_fields(self)  # compiled now, not in the next run (see ParticleState)
        self.st = st

    def close(self) -> None:
        """End a simulation's use of the grid (idempotent): it is kept with its particle
        state for the next simulation of the same box, or freed if the state is."""
        if self._tree is None or self in self.st._idle_grids.values():
            return
        if self.st._tree is None:
            self.destroy()
        else:
            self.st._idle_grids[self._shape] = self

    def destroy(self) -> None:
        """Free the fields; the grid is unusable afterwards."""
        tree, self._tree = self._tree, None
        if tree is not None:
            tree.destroy()

    @ti.func
    def cell_of(self, x: ti.math.vec2) -> ti.math.ivec2:
        cx = ti.cast(ti.floor((x[0] - self.origin) / self.cell), ti.i32)
        cy = ti.cast(ti.floor((x[1] - self.origin) / self.cell), ti.i32)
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
            lo = ti.max(ci[0] - CELLS_PER_REACH, 0)
            hi = ti.min(ci[0] + CELLS_PER_REACH, self.ncx - 1)
            for dy in ti.static(range(-CELLS_PER_REACH, CELLS_PER_REACH + 1)):
                cy = ci[1] + dy
                if 0 <= cy < self.ncy:
                    row = cy * self.ncx
                    # the cells lo..hi of this row are consecutive in cell_list
                    for k in range(self.cell_start[row + lo], self.cell_start[row + hi + 1]):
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
