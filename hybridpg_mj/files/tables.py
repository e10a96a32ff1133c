"""Tidy result tables: a list of dicts to a Parquet file (pyarrow) and back.

One row per dict, one column per key (in order of first appearance; a missing key is null).
The column type follows the values, so that pandas and others read them as meant:

- ``bool`` -> bool; ``int`` -> int64; ``float`` (or ints and floats) -> float64, where ``±inf``
  and NaN stay what they are (``None`` is null, never NaN);
- ``str`` -> dictionary-encoded string (pandas reads it as a categorical of ``str``);
- arrays and lists -> list columns: fixed-size (nested for 2-D and up) when every row's array
  has the same shape, variable-size otherwise; elements bool, int64, float64 or string as
  above (``None`` inside a float list is a null element);
- a column whose values are all ``None`` -> null type.

Anything else (mixed kinds, dicts, objects) raises ``TypeError`` naming the column.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hybridpg_mj import __version__


def write_parquet(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` to ``path`` as one Parquet table (types as in the module docstring)."""
    pq.write_table(to_table(rows), Path(path))


def read_parquet(path: Path) -> list[dict[str, Any]]:
    """The rows of a table written by :func:`write_parquet`; list columns as numpy arrays."""
    table = pq.read_table(Path(path))
    columns = {}
    for name, column in zip(table.column_names, table.columns, strict=True):
        values = column.to_pylist()
        if pa.types.is_list(column.type) or pa.types.is_fixed_size_list(column.type):
            values = [None if v is None else _array(v) for v in values]
        columns[name] = values
    return [dict(zip(columns, row, strict=True)) for row in zip(*columns.values(), strict=True)]


def to_table(rows: list[dict[str, Any]]) -> pa.Table:
    """The ``pyarrow.Table`` that :func:`write_parquet` writes."""
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    arrays = [_column(name, [_plain(row.get(name)) for row in rows]) for name in names]
    schema = pa.schema([pa.field(name, a.type) for name, a in zip(names, arrays, strict=True)],
                       metadata={"created_by": f"hybridpg_mj {__version__}"})
    return pa.Table.from_arrays(arrays, schema=schema)


def _plain(value: Any) -> Any:
    """numpy scalars and 0-d arrays to Python scalars."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "str"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "list"
    return type(value).__name__


_SCALAR_TYPES = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64()}


def _column(name: str, values: list[Any]) -> pa.Array:
    kinds = {_kind(v) for v in values if v is not None}
    if not kinds:
        return pa.nulls(len(values))
    if kinds == {"int", "float"}:
        kinds = {"float"}
    if len(kinds) > 1:
        raise TypeError(f"column {name!r} mixes {', '.join(sorted(kinds))}")
    (kind,) = kinds
    if kind in _SCALAR_TYPES:
        return pa.array(values, type=_SCALAR_TYPES[kind])
    if kind == "str":
        return pa.array(values, type=pa.string()).dictionary_encode()
    if kind == "list":
        return _list_column(name, values)
    raise TypeError(f"column {name!r}: cannot store {kind} values")


def _list_column(name: str, values: list[Any]) -> pa.Array:
    arrays = [None if v is None else np.asarray(v) for v in values]
    present = [a for a in arrays if a is not None]
    element = _element_type(name, present)
    shapes = {a.shape for a in present}
    ndims = {a.ndim for a in present}
    if len(ndims) > 1:
        raise TypeError(f"column {name!r} mixes arrays of {sorted(ndims)} dimensions")
    if len(shapes) == 1 and 0 not in next(iter(shapes)):
        (shape,) = shapes
        if element != pa.string() and not any(a.dtype == object for a in present):
            return _fixed_size(arrays, shape, element)
        list_type = element
        for size in reversed(shape):
            list_type = pa.list_(list_type, size)
    else:
        list_type = element
        for _ in range(ndims.pop()):
            list_type = pa.list_(list_type)
    return pa.array([None if a is None else a.tolist() for a in arrays], type=list_type)


def _element_type(name: str, arrays: list[np.ndarray]) -> pa.DataType:
    kinds = set()
    for a in arrays:
        if a.dtype == object:
            kinds |= {_kind(_plain(v)) for v in a.ravel() if v is not None}
        elif a.dtype.kind == "b":
            kinds.add("bool")
        elif a.dtype.kind in "iu":
            kinds.add("int")
        elif a.dtype.kind == "f":
            kinds.add("float")
        elif a.dtype.kind == "U":
            kinds.add("str")
        else:
            kinds.add(a.dtype.name)
    if not kinds or kinds == {"int", "float"}:
        return pa.float64()
    if kinds == {"str"}:
        return pa.string()
    if len(kinds) == 1 and next(iter(kinds)) in _SCALAR_TYPES:
        return _SCALAR_TYPES[kinds.pop()]
    raise TypeError(f"column {name!r}: list elements must be numbers, booleans or strings, "
                    f"got {', '.join(sorted(kinds))}")


def _fixed_size(arrays: list[np.ndarray | None], shape: tuple[int, ...],
                element: pa.DataType) -> pa.Array:
    """Nested fixed-size lists of ``shape`` built from one flat buffer (fast, no Python loop
    over the elements); a ``None`` row is null."""
    dtype = element.to_pandas_dtype()
    block = np.zeros((len(arrays), *shape), dtype=dtype)
    for i, a in enumerate(arrays):
        if a is not None:
            block[i] = a
    result: pa.Array = pa.array(block.ravel(), type=element)
    for size in reversed(shape[1:]):
        result = pa.FixedSizeListArray.from_arrays(result, size)
    mask = pa.array([a is None for a in arrays]) if any(a is None for a in arrays) else None
    return pa.FixedSizeListArray.from_arrays(result, shape[0], mask=mask)


def _array(value: list) -> np.ndarray:
    """A list cell read back: a numpy array (float with NaN where an element was null)."""
    try:
        array = np.asarray(value)
    except ValueError:  # ragged
        return np.asarray(value, dtype=object)
    if array.dtype == object:  # null elements of a number list
        try:
            return np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            pass
    return array
