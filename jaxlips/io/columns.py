"""Two-column number tables in CSV files (an activation's ``t,a`` rows, a glue profile's ``x,g``)."""

from __future__ import annotations

import numpy as np

__all__ = ["read_columns_csv", "checked_table"]


def read_columns_csv(path, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """Rows of two numbers from a CSV file (an optional header line; comments with ``#``) -> the two
    columns. ``names`` only words the errors. Raises ValueError with the file's name on anything else."""
    cols = ",".join(names)
    try:
        rows = np.genfromtxt(path, delimiter=",", comments="#", dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read rows {cols}: {e}") from None
    if rows.size and np.isnan(rows[0]).all():
        rows = rows[1:]  # a header line
    if rows.ndim != 2 or rows.shape[0] < 1 or rows.shape[1] != 2:
        raise ValueError(f"{path}: expected rows '{cols}' (two numbers per line), got shape {rows.shape}")
    if np.isnan(rows).any():
        bad = int(np.flatnonzero(np.isnan(rows).any(1))[0])
        raise ValueError(f"{path}: row {bad + 1} is not two numbers {cols}")
    return rows[:, 0], rows[:, 1]


def checked_table(x, y, *, what: str, names: tuple[str, str], x_unit: str = "") -> tuple[np.ndarray, np.ndarray]:
    """A piecewise-linear table's columns as float64 vectors, checked: as many x as y values (at least
    one), all finite, x strictly increasing, y >= 0. Raises ValueError in one line naming ``what``
    (e.g. "activation") and the columns' ``names``."""
    xs = np.asarray(x, np.float64).reshape(-1)
    ys = np.asarray(y, np.float64).reshape(-1)
    nx, ny = names
    if xs.shape != ys.shape or xs.size < 1:
        raise ValueError(f"{what} needs as many {nx} as {ny} values (got {xs.size} and {ys.size}), at least one")
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
        raise ValueError(f"{what} {nx} and {ny} values must be finite")
    if np.any(np.diff(xs) <= 0):
        raise ValueError(f"{what} {nx} must be strictly increasing")
    if np.any(ys < 0):
        raise ValueError(f"{what} {ny} must be >= 0 (got {ys.min():g} at {nx} = {xs[ys.argmin()]:g}{x_unit})")
    return xs, ys
