"""The target shapes of a batch as the fused step reads them: one entry per distinct
shape, and each swarm's slot in it.

Why: swarms of one batch can follow different curves: a ``shape_sampler`` (RandomShape)
gives each swarm its own, a schedule switches each swarm's target on its own clock (a
desynchronised dynamic batch), and a schedule holds several shapes. The fused step reads
each swarm's tables through its slot, so every batch takes the one compiled step path.

An entry holds one shape's tables, none of them copied (the caches of
:func:`~formation_env.core.closest.curve_table` and
:func:`~formation_env.core.closest.run_grid` own the arrays; a grid is about 6 MB):

* the IP as :class:`~formation_env.shapes.kernels.IPTables` (F and ∇F);
* the closest point's :class:`~formation_env.core.closest.CurveTable` and
  :class:`~formation_env.core.closest.RunGrid`;
* the :class:`~formation_env.shapes.arclength.ArcTable` (the ring along the curve);
* the observation's constant: the shape's size (the scale of F).

The entries live in a ``numba.typed.List`` of plain tuples (the kernel names them again,
see :func:`formation_env.core.fast.shape_views`); it is built and grown by compiled,
cached functions, because the typed list's own methods compile anew in every process
(about 1 s). Entries that no swarm uses any more are dropped once the bank holds more
than :data:`SPARE_ENTRIES` beyond the batch size (:meth:`ShapeBank.crowded`).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba.typed import List

from formation_env._jit import kernel_array

__all__ = ["SPARE_ENTRIES", "TASK_ROWS", "ShapeBank", "check_task_rows", "shape_entry"]

#: rows of the closest-point task buffer of the fused step (refinements solved per pass)
TASK_ROWS: int = 1024
#: entries a bank keeps beyond one per swarm before it drops the unused ones
SPARE_ENTRIES: int = 16


def shape_entry(shape: Any, grid_half: float, cells: int) -> tuple:
    """One shape's entry, as the plain tuple the fused step reads.

    Args:
        shape: a :class:`~formation_env.shapes.Shape`.
        grid_half: the closest-point grid covers ``[−grid_half, grid_half]²`` of the
            shape's frame.
        cells: cells of that grid a side.

    Raises:
        ValueError: see :func:`check_task_rows`.
    """
    from formation_env.core.closest import curve_table, run_grid
    from formation_env.shapes.kernels import ip_tables

    ip = shape._ip
    tables = ip_tables(ip.center, ip.scale, kernel_array(ip.cheb_coeffs, np.float64))
    table = curve_table(shape)
    grid = check_task_rows(run_grid(shape, grid_half, cells))
    arc = shape.arc_table
    return (
        (float(tables.origin_x), float(tables.origin_y), float(tables.inv_scale),
         kernel_array(tables.cheb, np.float64)),
        (kernel_array(table.coef, np.float64), float(table.h), float(table.bound)),
        (float(grid.origin), float(grid.cell), int(grid.n), kernel_array(grid.start, np.int32),
         kernel_array(grid.runs, np.int32), kernel_array(grid.padded, np.float64),
         float(grid.spacing), kernel_array(grid.certified, np.float64)),
        (float(arc.step), kernel_array(arc.s, np.float64), kernel_array(arc.speed, np.float64),
         float(arc.perimeter)),
        (float(shape.size),),
    )  # fmt: skip


def check_task_rows(grid: Any) -> Any:
    """``grid`` (a :class:`~formation_env.core.closest.RunGrid`), if the closest point's
    task buffer holds one robot's refinements on its curve.

    Raises:
        ValueError: if it cannot (one row per coarse sample at worst, plus three).
    """
    samples = grid.padded.shape[0] - 2
    if samples + 3 > TASK_ROWS:
        raise ValueError(
            f"the fused step's closest point handles at most {TASK_ROWS - 3} coarse "
            f"samples per curve, got {samples}"
        )
    return grid


@numba.njit(cache=True)
def _new_list(entry):
    out = List()
    out.append(entry)
    return out


@numba.njit(cache=True)
def _append(entries, entry):
    entries.append(entry)
    return len(entries) - 1


class ShapeBank:
    """The entries of the shapes a core's swarms follow, and each swarm's slot.

    Args:
        grid_half: the closest-point grid's half size in the shape frame (the arena, or
            with a moving target every shape-frame image of it).
        cells: that grid's cells a side.
    """

    def __init__(self, grid_half: float, cells: int) -> None:
        self.grid_half = float(grid_half)
        self.cells = int(cells)
        #: the typed list the kernel reads (None until the first shape)
        self.entries: Any = None
        self._shapes: list[Any] = []  # held, so that an id stays the shape's
        self._slot: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self._shapes)

    def _add(self, shape: Any) -> int:
        entry = shape_entry(shape, self.grid_half, self.cells)
        if self.entries is None:
            self.entries = _new_list(entry)
            slot = 0
        else:
            slot = int(_append(self.entries, entry))
        self._shapes.append(shape)
        self._slot[id(shape)] = slot
        return slot

    def slot_of(self, shape: Any) -> int:
        """The slot of ``shape``, added to the bank if it lacks it."""
        slot = self._slot.get(id(shape))
        return self._add(shape) if slot is None else slot

    def crowded(self, num_swarms: int) -> bool:
        """Whether the bank holds more than ``num_swarms + SPARE_ENTRIES`` entries (then
        :meth:`clear` it and take every swarm's slot anew)."""
        return len(self._shapes) > num_swarms + SPARE_ENTRIES

    def clear(self) -> None:
        """Drop every entry (the slots handed out so far are void)."""
        self.entries = None
        self._shapes = []
        self._slot = {}
