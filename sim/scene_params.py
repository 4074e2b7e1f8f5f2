"""Scene parameters changed between steps: springs, vortices and tornadoes, the magnetic field,
planes' restitution and friction, drag.

``ParticleSystem`` and ``BatchSystem`` expose these as methods (``set_springs``,
``set_vortex``, ``set_magnetic_field``, ``set_planes``, ``set_drag``); the functions here
check the new values as the forces' constructors do and compute what the packed arrays must
hold. A system also replaces
its force objects with updated copies, so that energies, stable steps and a later repack see
the new values; a batch writes only the copies asked for. Nothing is recompiled: the arrays
keep their shapes and types.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import validate as ck
from .forces import (
    DampedSprings,
    Force,
    MagneticField,
    ViscousDrag,
    Vortex,
    check_field_dim,
    field_vector,
)
from .kernels.layout import PL_KF, PL_KR, SP_KD, SP_KS, SP_REST, VX_AXIS, VX_C, VX_MAG, VX_PULL
from .plane import Plane


def spring_owners(forces: list[Force]) -> list[tuple[int, int, int]]:
    """``(force index, first spring, count)`` of each ``DampedSprings`` in ``forces``, in the
    packed order of the scene's springs."""
    owners = []
    start = 0
    for f_idx, force in enumerate(forces):
        if isinstance(force, DampedSprings):
            owners.append((f_idx, start, force.pairs.shape[0]))
            start += force.pairs.shape[0]
    return owners


def spring_indices(indices: ArrayLike | None, count: int) -> np.ndarray:
    """Spring indices ``(k,)`` into a scene of ``count`` springs (``None``: all of them)."""
    if count == 0:
        raise ValueError("the scene has no springs to change (add DampedSprings first)")
    if indices is None:
        return np.arange(count)
    return ck.index_array("indices", indices, (None,), count, single=True)


def spring_values(idx: np.ndarray, ks: ArrayLike | None, kd: ArrayLike | None,
                  rest: ArrayLike | None) -> dict[int, np.ndarray]:
    """The new values per packed row (``SP_KS``, ``SP_KD``, ``SP_REST``): each ``(k,)``,
    finite and >= 0; at least one must be given."""
    rows = {}
    for row, name, value in ((SP_KS, "ks", ks), (SP_KD, "kd", kd), (SP_REST, "rest", rest)):
        if value is not None:
            rows[row] = ck.non_negative_array(name, ck.per_item(name, value, idx.shape[0],
                                                                 what="index"))
    if not rows:
        raise ValueError("set_springs needs at least one of ks (N/m), kd (kg/s), rest (m)")
    return rows


def vortex_index(forces: list[Force], k: object) -> tuple[int, int]:
    """Vortex ``k`` (counted in the order added): its row in the packed ``vort`` and its
    position in ``forces``."""
    vortices = [i for i, f in enumerate(forces) if isinstance(f, Vortex)]
    if not vortices:
        raise ValueError("the scene has no Vortex or Tornado to change")
    row = ck.integer("k", k, 0, len(vortices) - 1)
    return row, vortices[row]


def vortex_rows(bases: list[Vortex], d: int, x: np.ndarray,
                changes: dict[str, object]) -> tuple[list[Vortex], np.ndarray]:
    """The vortices ``bases`` (one per row) with ``changes`` applied, each a constructor value
    or, for several rows, one per row along a leading axis; validated, bound to positions
    ``x`` ``(n, d)``, and their packed rows ``(rows, VX_COLS)``."""
    if not changes:
        raise ValueError("set_vortex needs at least one parameter to change: center, "
                         "magnitude, tightness, axis, core (pull for a Tornado)")
    count = len(bases)
    new = []
    for r, base in enumerate(bases):
        vortex = base.replaced(**{key: _row_value(key, value, r, count)
                                  for key, value in changes.items()})
        vortex.bind(x)
        new.append(vortex)
    return new, np.stack([v.row(d) for v in new])


#: the vortex parameters ``vortex_columns`` writes for a whole batch at once
FAST_VORTEX_KEYS = ("center", "magnitude", "pull")


def vortex_columns(rows: np.ndarray, d: int, tornado: bool,
                   changes: dict[str, object]) -> np.ndarray | None:
    """The packed rows ``rows`` ``(count, VX_COLS)`` of ``count`` copies' vortex with new
    ``center`` (m), ``magnitude`` and, for a Tornado, ``pull``, each one value for all copies
    or one per copy along a leading axis (also for one copy), written column by column with
    no object per copy (a steered tornado's every step). Returns ``None`` where this path
    does not apply (other parameters, or values of another shape): ``vortex_rows`` then takes
    the change, and its constructor checks say what is wrong."""
    count = rows.shape[0]
    keys = FAST_VORTEX_KEYS if tornado else FAST_VORTEX_KEYS[:2]
    if not changes or any(key not in keys for key in changes):
        return None
    values = {}
    for key, value in changes.items():
        arr = ck.as_array(key, value)  # real and finite, or a ValueError naming the key
        one = (d,) if key == "center" else ()
        if arr.shape != one and arr.shape != (count, *one):
            return None
        values[key] = arr
    new = rows.copy()
    if "center" in values:
        new[:, VX_C:VX_C + d] = values["center"]
    if "magnitude" in values:  # in 2-D the axis is +-z and its sign goes into the magnitude
        sense = 1.0 if d == 3 else np.sign(new[:, VX_AXIS + 2])
        new[:, VX_MAG] = values["magnitude"] * sense
    if "pull" in values:
        new[:, VX_PULL] = values["pull"]
    return new


def _row_value(key: str, value: object, r: int, count: int) -> object:
    """Row ``r``'s value of a per-copy parameter: the value itself, or its r-th entry when it
    has a leading axis of ``count`` entries beyond the parameter's own shape."""
    if count == 1:
        return value
    # real and finite, or a ValueError naming the key (ragged lists among them)
    arr = ck.as_array(key, value) if not isinstance(value, (int, float)) else None
    vector = key in ("center", "axis")
    if arr is not None and arr.ndim == (2 if vector else 1):
        if arr.shape[0] != count:
            raise ValueError(f"{key} must be one value for every copy or one per copy "
                             f"({count}), got shape {arr.shape}")
        return arr[r]
    return value


def magnetic_force(forces: list[Force]) -> int:
    """The position of the scene's one ``MagneticField`` in ``forces``."""
    found = [i for i, f in enumerate(forces) if isinstance(f, MagneticField)]
    if len(found) != 1:
        raise ValueError("set_magnetic_field needs a scene with exactly one MagneticField, "
                         f"this one has {len(found)}")
    return found[0]


def magnetic_rows(field: MagneticField, B: ArrayLike, x: np.ndarray, n: int,
                  count: int, keep: bool = True) -> tuple[MagneticField | None, np.ndarray]:
    """The new field (B in T; 2-D: a scalar, 3-D: a 3-vector; or one per copy along a leading
    axis of ``count``) and the packed q B rows ``(count, 3, n)``, checked as
    ``MagneticField(B, q).bind(x)`` checks them. The field object comes back only for one
    field and ``keep`` (a system keeps it; a batch keeps none, and building one would cost
    a copy's reset a third of its time), else ``None``."""
    d = x.shape[1]
    B_arr = ck.as_array("B", B)
    one = () if d == 2 else (3,)  # one field's shape: the out-of-plane scalar, a 3-vector
    per_copy = B_arr.ndim == len(one) + 1
    if (per_copy and B_arr.shape != (count, *one)) or B_arr.ndim > len(one) + 1:
        what = "the out-of-plane scalar" if d == 2 else "a 3-vector"
        raise ValueError(f"B must be one field for every copy or one per copy: in {d}-D "
                         f"{what} (T) for all, or shape {(count, *one)} with one per copy; "
                         f"got shape {B_arr.shape}")
    q = ck.per_item("q", field.q, n)
    if keep and (not per_copy or count == 1):
        new = MagneticField(B_arr[0] if per_copy else B_arr, q)
        new.bind(x)
        return new, np.broadcast_to(new.B[:, None] * q[None, :], (count, 3, n))
    fields = np.zeros((count, 3))
    if per_copy and d == 2:
        fields[:, 2] = B_arr
    elif per_copy:
        fields[:] = B_arr
    else:
        vector, planar = field_vector(B_arr)
        check_field_dim(vector, planar, d)
        fields[:] = vector
    with np.errstate(over="ignore", invalid="ignore"):
        rows = fields[:, :, None] * q[None, None, :]
    if not np.isfinite(rows).all():
        big = float(np.abs(B_arr).max())
        raise ValueError(f"q * B must be finite in float64 (|q B| <= 1.8e308 C T), got B up "
                         f"to {big:g} T and q up to {float(np.abs(q).max()):g}")
    return None, rows


def plane_values(planes: tuple[Plane, ...], indices: ArrayLike | None,
                 restitution: ArrayLike | None, friction: ArrayLike | None
                 ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """``set_planes``' arguments checked: plane indices ``(k,)`` (counted in the order added;
    ``None``: all) and the new values per packed column (``PL_KR``: restitution in [0, 1],
    ``PL_KF``: friction >= 0), each ``(k,)``."""
    if not planes:
        raise ValueError("the scene has no planes to change (add a Plane first)")
    idx = (np.arange(len(planes)) if indices is None else
           ck.index_array("indices", indices, (None,), len(planes), single=True))
    cols = {}
    if restitution is not None:
        kr = ck.per_item("restitution", restitution, idx.shape[0], what="index")
        if ((kr < 0.0) | (kr > 1.0)).any():
            raise ValueError(f"restitution must be in [0, 1], got {kr.tolist()}")
        cols[PL_KR] = kr
    if friction is not None:
        cols[PL_KF] = ck.non_negative_array(
            "friction", ck.per_item("friction", friction, idx.shape[0], what="index"))
    if not cols:
        raise ValueError("set_planes needs restitution (in [0, 1]) or friction (>= 0)")
    return idx, cols


def replaced_plane(plane: Plane, cols: dict[int, np.ndarray], k: int) -> Plane:
    """``plane`` with entry ``k`` of the new ``cols`` (``plane_values``) applied."""
    return Plane(plane.point, plane.normal,
                 float(cols[PL_KR][k]) if PL_KR in cols else plane.restitution,
                 float(cols[PL_KF][k]) if PL_KF in cols else plane.friction,
                 plane.eps, plane.rest_speed)


def drag_force(forces: list[Force]) -> int:
    """The position of the scene's one ``ViscousDrag`` in ``forces``."""
    found = [i for i, f in enumerate(forces) if isinstance(f, ViscousDrag)]
    if len(found) != 1:
        raise ValueError("set_drag needs a scene with exactly one ViscousDrag, this one has "
                         f"{len(found)}")
    return found[0]


def drag_values(k: ArrayLike, n: int) -> np.ndarray:
    """Drag coefficients (kg/s) per particle ``(n,)``, finite and >= 0, from a scalar or one
    per particle."""
    return ck.non_negative_array("k", ck.per_item("k", k, n))
