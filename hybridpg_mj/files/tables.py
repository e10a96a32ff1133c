"""Tidy result tables: Parquet files (pyarrow) with a declared schema, or inferred from rows.

**Declared schemas** (the result tables of the experiments; the file contract):
:func:`declare` builds a ``pyarrow.Schema`` from fields, :func:`conform` turns columns (or
:func:`to_table` rows) into a table of exactly that schema, and :func:`write_table` writes
it.  The schema decides every type, never the data:

- a categorical column (:func:`category`) is a dictionary column whose dictionary is the
  field's FULL, fixed category list in its fixed order (kept in the field's metadata under
  ``categories``), whatever subset the rows hold, so pandas reads the same categories from
  every file and ``pd.concat`` of two files keeps the column categorical; a value outside
  the list is refused;
- a nullable integer field is pyarrow int64 with nulls that pandas reads as ``Int64`` (the
  schema carries pandas metadata saying so), a nullable boolean is pandas ``boolean``;
- float64 keeps ``±inf`` and NaN as they are (``None`` is null, never NaN);
- a field declared not nullable refuses nulls; a column the schema does not have, or a
  schema column the data does not have, is refused (``ValueError`` naming it).

**Inferred** (:func:`write_parquet`, ``to_table(rows)`` without a schema; other tables): one
row per dict, one column per key (in order of first appearance; a missing key is null).  The
column type follows the values:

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

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hybridpg_mj import __version__

CATEGORIES = b"categories"
"""Field metadata key of a categorical field: its category list, as JSON."""
INDEX_TYPE = pa.int32()
"""Index type of every dictionary column (what the Parquet reader gives back)."""


# ----------------------------------------------------------------------- declared schemas


def field(name: str, type: pa.DataType, nullable: bool = False) -> pa.Field:
    """A declared field; not nullable unless said."""
    return pa.field(name, type, nullable=nullable)


def category(name: str, categories: Iterable[str], nullable: bool = False) -> pa.Field:
    """A categorical field: dictionary of ``categories`` (all of them, in this order)."""
    cats = [str(c) for c in categories]
    if len(set(cats)) != len(cats) or not cats:
        raise ValueError(f"field {name!r}: categories must be distinct and not empty")
    return pa.field(name, pa.dictionary(INDEX_TYPE, pa.string()), nullable=nullable,
                    metadata={CATEGORIES: json.dumps(cats)})


def categories(f: pa.Field) -> tuple[str, ...] | None:
    """The fixed category list of a categorical field (None for other fields)."""
    if not f.metadata or CATEGORIES not in f.metadata:
        return None
    return tuple(json.loads(f.metadata[CATEGORIES]))


def declare(fields: Sequence[pa.Field], metadata: Mapping[str, str] | None = None
            ) -> pa.Schema:
    """The schema of ``fields`` with ``created_by``, pandas metadata (so that nullable
    integers read as ``Int64``) and any ``metadata``."""
    names = [f.name for f in fields]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate column names in {names}")
    meta = {"created_by": f"hybridpg_mj {__version__}", **(metadata or {}),
            "pandas": json.dumps(_pandas_metadata(fields), separators=(",", ":"))}
    return pa.schema(fields, metadata=meta)


def _pandas_metadata(fields: Sequence[pa.Field]) -> dict:
    """The ``pandas`` schema metadata pyarrow reads to choose pandas dtypes."""
    columns = []
    for f in fields:
        t, meta = f.type, None
        if pa.types.is_dictionary(t):
            pandas_type, numpy_type = "categorical", str(INDEX_TYPE)
            meta = {"num_categories": len(categories(f) or ()), "ordered": False}
        elif pa.types.is_integer(t):
            pandas_type = numpy_type = str(t.to_pandas_dtype().__name__)
            if f.nullable:  # int64 -> Int64, uint8 -> UInt8
                numpy_type = ("U" + numpy_type[1:].capitalize() if numpy_type[0] == "u"
                              else numpy_type.capitalize())
        elif pa.types.is_boolean(t):
            pandas_type, numpy_type = "bool", "boolean" if f.nullable else "bool"
        elif pa.types.is_floating(t):
            pandas_type = numpy_type = str(t.to_pandas_dtype().__name__)
        elif pa.types.is_string(t) or pa.types.is_large_string(t):
            pandas_type, numpy_type = "unicode", "object"
        elif pa.types.is_null(t):
            pandas_type, numpy_type = "empty", "object"
        else:
            pandas_type, numpy_type = "object", "object"
        columns.append({"name": f.name, "field_name": f.name, "pandas_type": pandas_type,
                        "numpy_type": numpy_type, "metadata": meta})
    return {"index_columns": [], "column_indexes": [], "columns": columns,
            "creator": {"library": "hybridpg_mj", "version": __version__},
            "pandas_version": "3.0.0"}


def conform(columns: Mapping[str, Any], schema: pa.Schema) -> pa.Table:
    """The table of ``schema`` holding ``columns`` (name -> sequence or numpy array, all of
    one length): exactly the schema's columns, each converted to its declared type."""
    missing = [n for n in schema.names if n not in columns]
    extra = [n for n in columns if n not in schema.names]
    if missing or extra:
        raise ValueError("columns do not match the schema: "
                         + "; ".join(part for part in (
                             f"missing {missing}" if missing else "",
                             f"not in the schema {extra}" if extra else "") if part))
    lengths = {len(columns[n]) for n in schema.names}
    if len(lengths) > 1:
        raise ValueError(f"columns of different lengths {sorted(lengths)}")
    arrays = [_conform_column(f, columns[f.name]) for f in schema]
    return pa.Table.from_arrays(arrays, schema=schema)


def _conform_column(f: pa.Field, values: Any) -> pa.Array:
    cats = categories(f)
    if cats is not None:
        lookup = {c: i for i, c in enumerate(cats)}
        index = []
        for v in (values.tolist() if isinstance(values, np.ndarray) else values):
            if v is None:
                index.append(None)
            elif isinstance(v, str) and v in lookup:
                index.append(lookup[v])
            else:
                raise ValueError(f"column {f.name!r}: {v!r} is not one of {list(cats)}")
        array = pa.DictionaryArray.from_arrays(pa.array(index, type=INDEX_TYPE),
                                               pa.array(cats, type=f.type.value_type))
    else:
        if not isinstance(values, np.ndarray):
            values = [_plain(v) for v in values]
        try:
            array = pa.array(values, type=f.type)
        except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError) as err:
            raise TypeError(f"column {f.name!r} does not fit {f.type}: {err}") from None
    if not f.nullable and array.null_count:
        raise ValueError(f"column {f.name!r} is declared not nullable but has "
                         f"{array.null_count} nulls")
    return array


def rows_to_columns(rows: list[dict[str, Any]], names: Iterable[str]) -> dict[str, list]:
    """Columns of ``rows`` for the column ``names`` (a missing key is None); a key that is
    not among ``names`` raises ``ValueError``."""
    names = list(names)
    known = set(names)
    for row in rows:
        unknown = [k for k in row if k not in known]
        if unknown:
            raise ValueError(f"not in the schema: {unknown}")
    return {n: [row.get(n) for row in rows] for n in names}


def write_table(path: Path, table: pa.Table) -> None:
    """Write ``table`` (e.g. from :func:`conform`) to ``path``, its schema as it is."""
    from hybridpg_mj.files import fs

    fs.write_aside(Path(path), lambda fh: pq.write_table(table, fh))


def table_bytes(table: pa.Table) -> bytes:
    """The Parquet file of ``table`` as bytes (for an atomic write elsewhere)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


# ----------------------------------------------------------------------- inferred tables


def write_parquet(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` to ``path`` as one Parquet table (types inferred, as in the module
    docstring)."""
    write_table(path, to_table(rows))


def read_parquet(path: Path) -> list[dict[str, Any]]:
    """The rows of a Parquet table; list columns as numpy arrays, categories as ``str``."""
    table = pq.read_table(Path(path))
    columns = {}
    for name, column in zip(table.column_names, table.columns, strict=True):
        values = column.to_pylist()
        if pa.types.is_list(column.type) or pa.types.is_fixed_size_list(column.type):
            values = [None if v is None else _array(v) for v in values]
        columns[name] = values
    return [dict(zip(columns, row, strict=True)) for row in zip(*columns.values(), strict=True)]


def to_table(rows: list[dict[str, Any]], schema: pa.Schema | None = None) -> pa.Table:
    """The ``pyarrow.Table`` of ``rows``: of the declared ``schema`` (:func:`conform`; a key
    the schema lacks is refused, a missing key is null), else with inferred types (what
    :func:`write_parquet` writes)."""
    if schema is not None:
        return conform(rows_to_columns(rows, schema.names), schema)
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    arrays = [_column(name, [_plain(row.get(name)) for row in rows]) for name in names]
    schema = pa.schema([pa.field(name, a.type) for name, a in zip(names, arrays, strict=True)],
                       metadata={"created_by": f"hybridpg_mj {__version__}"})
    return pa.Table.from_arrays(arrays, schema=schema)


def infer_column(name: str, values: list[Any], categorical_strings: bool = True) -> pa.Array:
    """One column with its type inferred from ``values`` (as :func:`to_table` without a
    schema); strings plain (``pa.string()``) unless ``categorical_strings``."""
    values = [_plain(v) for v in values]
    array = _column(name, values)
    if not categorical_strings and pa.types.is_dictionary(array.type):
        array = array.cast(pa.string())
    return array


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
