"""A run's time series on disk, as one Parquet file.

Layout (readable by any Parquet reader, no need for this package):

* one ``float64`` column per scalar signal: a log entry of shape ``(T,)`` is stored under
  its own name, and an entry of shape ``(T, k)`` is flattened into ``k`` scalar columns
  ``name[0]``, ``name[1]``, ..., ``name[k-1]`` (e.g. ``F_c[3]`` is the first torque
  component of the interaction wrench);
* the run's metadata (a JSON-serialisable dict: scenario, limits, capture time, ...) as JSON
  text in the Parquet schema metadata under the key ``orbitgrasp``;
* each column's unit, frame and meaning as Parquet field metadata (keys ``unit``, ``frame``,
  ``meaning``), from the data dictionary :mod:`orbitgrasp.analysis.logschema` (docs/log.md);
  columns it does not know get none;
* the exact column layout (entry names, in order, and their widths) as JSON under the key
  ``orbitgrasp.columns``, so that :func:`read_log` inverts :func:`write_log` exactly even in
  corner cases such as ``(T, 1)`` entries. Files without it (written by other tools) are
  re-stacked from the ``name[i]`` pattern alone.

:func:`read_log` is the exact inverse of :func:`write_log`: same keys in the same order,
same shapes, dtype ``float64``, bit-identical values (NaN and inf included).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

META_KEY = b"orbitgrasp"
LAYOUT_KEY = b"orbitgrasp.columns"

_INDEXED = re.compile(r"^(?P<name>.*)\[(?P<index>\d+)\]$")


def _json_default(obj: Any) -> Any:
    """Make numpy scalars and arrays JSON-serialisable (as Python numbers and lists)."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"meta value of type {type(obj).__name__} is not JSON-serialisable")


def write_log(path: str | Path, log: dict[str, np.ndarray], meta: dict, dictionary=None) -> Path:
    """Write a run's time series ``log`` and its ``meta`` dict to the Parquet file ``path``.

    Args:
        path: output file (parent directories are created).
        log: column name -> array of shape ``(T,)`` or ``(T, k)``; every entry must have the
            same ``T``. Values are stored as ``float64`` (booleans become 0.0/1.0).
        meta: JSON-serialisable dict (numpy scalars/arrays are converted to numbers/lists),
            stored in the schema metadata under ``orbitgrasp``.
        dictionary: the :mod:`~orbitgrasp.analysis.logschema` table whose unit, frame and
            meaning go into each column's field metadata (default: ``LOG_ENTRIES``).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: on ragged lengths, arrays with more than 2 dimensions, or names whose
            flattened columns would collide (e.g. a 1-D ``"a[0]"`` next to a 2-D ``"a"``).
    """
    path = Path(path)
    columns: dict[str, np.ndarray] = {}
    layout: list[list[Any]] = []
    T = None
    for name, values in log.items():
        if not isinstance(name, str):
            raise ValueError(f"column names must be strings, got {name!r}")
        a = np.asarray(values, dtype=np.float64)
        if a.ndim not in (1, 2):
            raise ValueError(f"column {name!r}: expected shape (T,) or (T, k), got {a.shape}")
        if T is None:
            T = a.shape[0]
        elif a.shape[0] != T:
            raise ValueError(f"column {name!r} has {a.shape[0]} rows, expected {T}")
        if a.ndim == 1:
            flat = {name: a}
            layout.append([name, None])
        else:
            flat = {f"{name}[{i}]": a[:, i] for i in range(a.shape[1])}
            layout.append([name, int(a.shape[1])])
        for col, v in flat.items():
            if col in columns:
                raise ValueError(f"column {col!r} would be written twice (from entry {name!r})")
            columns[col] = np.ascontiguousarray(v)
    if T is None:
        T = 0
    schema_meta = {
        META_KEY: json.dumps(meta, default=_json_default).encode("utf-8"),
        LAYOUT_KEY: json.dumps(layout).encode("utf-8"),
    }
    from .logschema import LOG_ENTRIES, describe

    table_of = LOG_ENTRIES if dictionary is None else dictionary
    fields = []
    for c in columns:
        d = describe(c, table_of)
        md = None if d is None else {k.encode(): v.encode("utf-8") for k, v in d.items()}
        fields.append(pa.field(c, pa.float64(), nullable=False, metadata=md))
    schema = pa.schema(fields, metadata=schema_meta)
    table = pa.Table.from_arrays([pa.array(v, type=pa.float64()) for v in columns.values()], schema=schema)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path


def _restack_by_pattern(names: list[str]) -> list[list[Any]]:
    """Layout ``[[entry, width or None], ...]`` inferred from ``name[i]`` column names."""
    groups: dict[str, dict[int, str]] = {}
    order: list[tuple[str, bool]] = []
    for col in names:
        m = _INDEXED.match(col)
        if m is None:
            order.append((col, False))
            continue
        base, i = m.group("name"), int(m.group("index"))
        if base not in groups:
            groups[base] = {}
            order.append((base, True))
        groups[base][i] = col
    layout = []
    for base, indexed in order:
        if not indexed:
            layout.append([base, None])
            continue
        idx = sorted(groups[base])
        if idx != list(range(len(idx))):
            raise ValueError(f"columns of {base!r} are not indexed 0..k-1: {idx}")
        layout.append([base, len(idx)])
    return layout


def read_log(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """Read a file written by :func:`write_log`: the exact inverse.

    Returns:
        ``(log, meta)``: ``log`` maps each entry name to a ``float64`` array of shape
        ``(T,)`` (scalar columns) or ``(T, k)`` (columns ``name[0..k-1]`` re-stacked in index
        order); ``meta`` is the dict stored under ``orbitgrasp`` (``{}`` if absent).
    """
    table = pq.read_table(Path(path))
    md = table.schema.metadata or {}
    meta = json.loads(md[META_KEY].decode("utf-8")) if META_KEY in md else {}
    names = table.column_names
    if LAYOUT_KEY in md:
        layout = json.loads(md[LAYOUT_KEY].decode("utf-8"))
    else:
        layout = _restack_by_pattern(names)

    def col(name: str) -> np.ndarray:
        return table.column(name).to_numpy().astype(np.float64, copy=True)

    log: dict[str, np.ndarray] = {}
    for name, width in layout:
        if width is None:
            log[name] = col(name)
        else:
            T = table.num_rows
            a = np.empty((T, width), dtype=np.float64)
            for i in range(width):
                a[:, i] = col(f"{name}[{i}]")
            log[name] = a
    return log, meta
