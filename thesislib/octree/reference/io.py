"""Reading and writing OctNet's binary ``.oc`` format (``core/src/io.cpp``).

Layout (little endian): int32 magic 31193; int32 n, grid_depth, grid_height, grid_width,
feature_size, n_leafs; int32 trees[n_blocks*4]; float32 data[n_leafs*feature_size];
int32 prefix_leafs[n_blocks].
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from thesislib.atomic import write_bytes

from .bits import N_TREE_INTS
from .container import GridOctree

OC_MAGIC = 31193
_HEADER = ("magic", "n", "grid_depth", "grid_height", "grid_width", "feature_size", "n_leafs")


def write_oc(o: GridOctree, path) -> None:
    """Write a grid-octree to an OctNet ``.oc`` file atomically.

    .. math:: \\text{file} = [31193, N, D, H, W, C, n_\\text{leaves}]\\,\\|\\,\\text{trees}\\,\\|\\,
              \\text{data}\\,\\|\\,\\text{prefix\\_leafs}

    The bytes go to a temporary file in the same folder, renamed over ``path`` with
    ``os.replace``, so a failed write never leaves a half-written file.  float64 data
    is stored as float32 (the format's type).

    Parameters
    ----------
    o : GridOctree
        A valid grid-octree.
    path : str or path-like

    Returns
    -------
    None

    Raises
    ------
    ValueError
        If ``o`` is invalid.

    Thesis: §4.3.1.1 (memory layout); OctNet ``octree_write_cpu``
    """
    o.validate()
    path = Path(path)
    header = np.array([OC_MAGIC, *o.grid, o.channels, o.n_leaves], dtype="<i4")
    payload = b"".join([header.tobytes(), o.trees.astype("<i4").tobytes(),
                        o.data.astype("<f4").tobytes(), o.prefix_leafs.astype("<i4").tobytes()])
    write_bytes(path, payload)


def _field(buf: bytes, offset: int, count: int, dtype: str, name: str, path) -> tuple[np.ndarray, int]:
    nbytes = count * 4
    if offset + nbytes > len(buf):
        raise ValueError(f"read_oc: {path}: file truncated in field {name!r} (needs {nbytes} bytes "
                         f"at offset {offset}, file has {len(buf)})")
    return np.frombuffer(buf, dtype=dtype, count=count, offset=offset).copy(), offset + nbytes


def read_oc(path) -> GridOctree:
    """Read an OctNet ``.oc`` file.

    .. math:: \\text{inverse of } \\texttt{write\\_oc}: \\text{bit-exact for float32 data}

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    GridOctree
        float32 data.

    Raises
    ------
    ValueError
        Naming the field that failed: wrong magic number (a foreign file), negative or
        zero sizes, truncation inside a field, trailing bytes, or an invalid tree.

    Thesis: §4.3.1.1 (memory layout); OctNet ``octree_read_cpu``
    """
    buf = Path(path).read_bytes()
    offset = 0
    header = {}
    for name in _HEADER:
        value, offset = _field(buf, offset, 1, "<i4", name, path)
        header[name] = int(value[0])
    if header["magic"] != OC_MAGIC:
        raise ValueError(f"read_oc: {path}: field 'magic' is {header['magic']}, expected {OC_MAGIC} "
                         f"(not an OctNet .oc file)")
    for name in _HEADER[1:6]:
        if header[name] < 1:
            raise ValueError(f"read_oc: {path}: field {name!r} must be >= 1, got {header[name]}")
    if header["n_leafs"] < 0:
        raise ValueError(f"read_oc: {path}: field 'n_leafs' must be >= 0, got {header['n_leafs']}")
    grid = (header["n"], header["grid_depth"], header["grid_height"], header["grid_width"])
    n_blocks = int(np.prod(grid))
    trees, offset = _field(buf, offset, n_blocks * N_TREE_INTS, "<i4", "trees", path)
    data, offset = _field(buf, offset, header["n_leafs"] * header["feature_size"], "<f4", "data", path)
    prefix, offset = _field(buf, offset, n_blocks, "<i4", "prefix_leafs", path)
    if offset != len(buf):
        raise ValueError(f"read_oc: {path}: {len(buf) - offset} unexpected bytes after field "
                         f"'prefix_leafs'")
    o = GridOctree(trees.reshape(n_blocks, N_TREE_INTS).astype(np.int32),
                   data.reshape(header["n_leafs"], header["feature_size"]).astype(np.float32),
                   prefix.astype(np.int32), grid)
    try:
        o.validate()
    except ValueError as err:
        raise ValueError(f"read_oc: {path}: {err}") from err
    return o
