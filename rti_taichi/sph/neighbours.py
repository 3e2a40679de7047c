"""Cell-linked-list neighbour search with a bounded neighbour table, in 2-D and 3-D.

Cells of size 1.5h (half the kernel support, :data:`CELLS_PER_REACH`) cover the box plus
a margin of 3h for the ghosts.
Particles are counted per cell in parallel, then placed in index order by a serial pass,
so every neighbour list comes out in the same order on every run (bit-reproducible sums).
"""

import itertools
import math

import taichi as ti

from .particles import ParticleState, zero_fields


class NeighbourOverflow(RuntimeError):
    pass


# Cells per kernel support: cells of reach / CELLS_PER_REACH, so a particle's candidates
# are the (2 C + 1)^d cells around its own.  With C = 2 in 2-D that is 5 x 5 cells of
# 1.5h, an area of 56 h^2 searched for the ~28 neighbours within 3h, against 81 h^2 with
# cells of 3h (3 x 3); in 3-D 5^3 cells, 422 h^3 for ~113 neighbours against 729 h^3.  A
# row of the stencil (along x) is one contiguous range of the cell-sorted list.
CELLS_PER_REACH = 2


def _shape(lengths, reach: float) -> tuple:
    """(cells along each axis, reach (m)): a grid's size, and every number about it that
    its kernel compiles in as a constant (the cells cover the box plus a margin of one
    reach for the ghosts)."""
    reach = float(reach)
    cell = reach / CELLS_PER_REACH
    return (tuple(int(math.ceil((a + 2 * reach) / cell)) + 1 for a in lengths), reach)


# The stencil's rows: offsets of the cells along the axes after the first (y in 2-D,
# (y, z) in 3-D), each row a contiguous range of cells along x.  In 2-D the order is
# the loop dy = -C..C of before, so the neighbour lists (and every sum) are unchanged.
_ROWS = {dim: [tuple(reversed(o)) for o in itertools.product(
    range(-CELLS_PER_REACH, CELLS_PER_REACH + 1), repeat=dim - 1)] for dim in (2, 3)}


@ti.data_oriented
class NeighbourGrid:
    def __new__(cls, st: ParticleState, lengths, reach: float):
        # the grid that an earlier simulation on the same (pooled) state closed, when
        # the box is the same: its kernel is found compiled (see particles._IdlePool)
        shape = _shape(lengths, reach)
        self = st._idle_grids.pop(shape, None)
        if self is None:
            self = super().__new__(cls)
            self._tree = None
        self._shape = shape
        return self

    def __init__(self, st: ParticleState, lengths, reach: float):
        if self._tree is not None:  # from the pool: back to the state of new fields
            zero_fields(self)
            return
        self.nc, self.reach = self._shape
        if len(self.nc) != st.dim:
            raise ValueError(f"a {len(self.nc)}-D grid for a {st.dim}-D state")
        self.ncx, self.dim = self.nc[0], len(self.nc)
        self.cell = self.reach / CELLS_PER_REACH
        self.origin = -self.reach
        ncell = math.prod(self.nc)
        self.ncell = ncell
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
    def cell_of(self, x):
        """The cell (integer vector) of position x, clamped to the grid."""
        c = ti.Vector.zero(ti.i32, self.dim)
        for a in ti.static(range(self.dim)):
            ca = ti.cast(ti.floor((x[a] - self.origin) / self.cell), ti.i32)
            c[a] = ti.min(ti.max(ca, 0), self.nc[a] - 1)
        return c

    @ti.func
    def _flat(self, c) -> ti.i32:
        """Row-major cell number, x fastest: (c_z n_y + c_y) n_x + c_x."""
        k = c[self.dim - 1]
        for a in ti.static(range(self.dim - 2, -1, -1)):
            k = k * self.nc[a] + c[a]
        return k

    @ti.kernel
    def _build(self, st: ti.template(), ncell: ti.i32) -> ti.i32:
        """``ncell`` is self.ncell as a run-time value: the trip count of the serial
        prefix sum (a serial loop of a constant trip count took LLVM 0.2 s to compile
        at every process start, see particles.ParticleState.n_serial)."""
        ntot = st.n_fluid + st.n_ghost[None]
        for c in self.cell_count:
            self.cell_count[c] = 0
            self.cell_fill[c] = 0
        for i in range(ntot):
            c = self._flat(self.cell_of(st.x[i]))
            self.pcell[i] = c
            ti.atomic_add(self.cell_count[c], 1)
        ti.loop_config(serialize=True)
        for c in range(ncell + 1):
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
            for off in ti.static(_ROWS[self.dim]):
                cr = ci
                inside = True
                for a in ti.static(range(1, self.dim)):
                    cr[a] = ci[a] + off[a - 1]
                    inside = inside and (0 <= cr[a] < self.nc[a])
                if inside:
                    cr[0] = 0
                    row = self._flat(cr)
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
        worst = self._build(self.st, self.ncell)
        if worst > self.st.nbr_cap:
            raise NeighbourOverflow(
                f"a particle has {worst} neighbours, more than the table's capacity "
                f"{self.st.nbr_cap}: the fluid is compressed far beyond its spacing here; "
                f"set solver.neighbour_capacity to at least {worst} to go on")
        return worst
