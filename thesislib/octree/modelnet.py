"""ModelNet meshes as OctNet inputs: OFF parsing, voxelization, grid-octrees, a cache, a Dataset.

The data of §4.4.1-§4.4.2 of the thesis: the ModelNet10 meshes (Wu et al., "3D ShapeNets:
A Deep Representation for Volumetric Shapes", CVPR 2015; academic research use only, see
``data/modelnet10/SOURCE.md``), turned into surface-occupancy grid-octrees exactly as
OctNet's ``Octree.create_from_off`` does, augmented by rotations about the up axis (§4.4.1)
or by the random rotations of the orientation task (§4.4.2, Eq. 4.15).

Conventions (written once, here)
    *Classes*: :data:`CLASSES`, the ten ModelNet10 folders in alphabetical order (the order
    of the official zip); the label of a shape is its class's index in that tuple.

    *Axes*: ModelNet's raw files are z-up (the thesis rotates "around the z-axis"; the beds,
    bathtubs and tables of the archive have their smallest extent along z).  As in OctNet's
    ``create_from_off``, vertex ``x`` runs along the grid's width ``W``, ``y`` along ``H`` and
    ``z`` along ``D``, so an occupancy grid ``occ[d, h, w]`` is indexed ``(z, y, x)`` and the
    up axis is the grid's first axis.

    *Normalisation* (OctNet ``OctreeFromMesh::rescale``, the thesis's padding): the
    bounding box of the vertices that faces reference is centred in the grid and its longest
    side scaled to ``R (1 - 1/16)`` voxels (``32^3 -> 30^3``, §4.4.1).  OctNet's ``pad`` is
    an integer number of voxels per side (``pad = 2`` at 64^3 in its ModelNet example, the
    same 1/16); here it is the fraction 1/16 at every resolution, so 8^3 keeps 0.25 voxels per
    side.

    *Occupancy*: a voxel is occupied iff a triangle meets the closed voxel box (OctNet's
    triangle-voxel test, touching counts), computed exactly by
    :func:`thesislib.octree.voxelize.voxelize_triangles` with ``closed=True``.  Because the
    box is centred and the convention is symmetric, a rotation of the mesh by 90 degrees about
    ``z`` is exactly ``np.rot90`` of the grid in its ``(H, W)`` axes, and the occupancy at
    ``R / 2`` is exactly the 2x max-pool of the occupancy at ``R`` (the normalised coordinates
    scale by exactly 2).

    *Octree*: every occupied voxel is a leaf at the finest level with value 1, all other space
    is summarised in the largest possible cells with value 0
    (:func:`thesislib.octree.fast.from_occupancy`), as OctNet's ``create_from_off`` with
    ``fit=False, pack=False``.

Where this differs from OctNet's ``create_from_off``: polygons with more than three corners
are fan-triangulated (OctNet exits on them); fused headers such as ``OFF3514 3546 0`` are
parsed directly (OctNet's ModelNet script rewrites the files first); broken files raise a
``ValueError`` naming the file (OctNet prints and calls ``exit``); the padding is a fraction,
not an integer number of voxels; vertices are kept in float64 (OctNet: float32).

Thesis: §4.4.1 (ModelNet10, occupancy grids with 1/16 padding, rotations about z),
§4.4.2 (random rotations within ±15° per axis as unit quaternions, Eq. 4.15)
"""
from __future__ import annotations

import argparse
import hashlib
import os
import re
import sys
import tarfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np
import torch
import trimesh

from thesislib import data as _data
from thesislib.atomic import atomic_path
from thesislib.octree import fast
from thesislib.octree.voxelize import DEFAULT_PADDING, normalize_mesh, voxelize_triangles

__all__ = [
    "CLASSES", "SPLITS", "RESOLUTIONS", "PADDING", "UP_AXIS", "CODE_VERSION", "SNAP_BITS", "ARCHIVE",
    "ORIENTATION_CLASSES",
    "Shape", "shapes", "read_member", "load_off", "load_shape", "up_rotation", "rotations_about_up",
    "quat_from_euler", "quat_to_matrix", "quat_multiply", "quat_conjugate", "matrix_to_quat",
    "angular_error", "random_orientations", "voxelize", "voxelize_pyramid", "octree",
    "preprocess", "point_cloud_octree", "OctreeCache", "default_cache_dir", "batch_octrees", "collate",
    "ModelNetOctrees", "build_cache", "PACK", "PACK_SETS", "pack_items", "write_pack", "main",
]

#: The ten ModelNet10 classes in alphabetical order (folder order of the official zip); label = index.
CLASSES: tuple[str, ...] = ("bathtub", "bed", "chair", "desk", "dresser", "monitor",
                            "night_stand", "sofa", "table", "toilet")
#: The official splits.
SPLITS: tuple[str, ...] = ("train", "test")
#: Resolutions R of the grids (multiples of 8 so that R^3 is a grid of shallow octrees).
RESOLUTIONS: tuple[int, ...] = (8, 16, 32, 64, 128, 256)
#: Fraction of each dimension kept free (Thesis §4.4.1: 32^3 -> 30^3).
PADDING: float = DEFAULT_PADDING
#: Class of the orientation task (§4.4.2: "chair": many samples, unambiguous rotations).
ORIENTATION_CLASSES: tuple[str, ...] = ("chair",)
#: Index of the up axis in vertex coordinates (z) -- the grid's first axis D.
UP_AXIS: int = 2
#: Version of the voxelization code; part of every cache key (bump it when results change).
CODE_VERSION: str = "modelnet-2"
#: Normalised coordinates are snapped to multiples of R 2^-SNAP_BITS around the centre (a
#: shift of at most 6e-8 voxels at 128^3), so that round-off in the scaling cannot move a
#: vertex across a voxel face: the bounding-box extremes land exactly on R p / 2 and
#: R (1 - p / 2), and the grid is invariant to the mesh's scale and translation.
SNAP_BITS: int = 30
#: Registered name of the archive of the ModelNet10 subset.
ARCHIVE: str = _data.MODELNET10_ARCHIVE
#: Registered name of the shipped occupancy pack (:func:`write_pack`), read by :class:`OctreeCache`.
PACK: str = "modelnet10/octrees-packed.npz"
#: The sets in the pack as ``(task, split, resolution)``: what notebooks 04-05 and 04-06 read
#: (the 8^3 classification sets, the 16^3 orientation sets, the 32^3 orientation test set),
#: plus the 32^3 classification test set on which the shipped classifier is evaluated.
PACK_SETS: tuple[tuple[str, str, int], ...] = (
    ("classification", "train", 8), ("classification", "test", 8),
    ("orientation", "train", 16), ("orientation", "test", 16),
    ("orientation", "test", 32), ("classification", "test", 32))


# ----------------------------------------------------------------------------- shape records
@dataclass(frozen=True)
class Shape:
    """One mesh of a ModelNet split.

    Attributes
    ----------
    name : str
        File stem, e.g. ``"chair_0890"``.
    cls : str
        Class name (a folder of the dataset).
    label : int
        Index of ``cls`` in the class list (:data:`CLASSES` for ModelNet10).
    member : str
        Path of the OFF file: the member name inside the archive
        (``"ModelNet10/chair/test/chair_0890.off"``) or an absolute file path for a folder tree.
    sha256 : str
        sha256 of the file's bytes (from ``SOURCE.md`` for archive members).
    size : int
        Size in bytes.
    in_archive : bool
        Whether ``member`` is read from the registered archive.

    Thesis: §4.4.1 (the ModelNet10 train/test split)
    """

    name: str
    cls: str
    label: int
    member: str
    sha256: str
    size: int
    in_archive: bool = True


def _check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"split: must be one of {SPLITS}, got {split!r}")
    return split


@lru_cache(maxsize=1)
def _archive_table() -> tuple[Shape, ...]:
    rows = []
    for member, (size, sha) in _data.modelnet10_members().items():
        _, cls, _split, fname = member.split("/")
        rows.append(Shape(fname[:-4], cls, CLASSES.index(cls), member, sha, size))
    return tuple(rows)


def _folder_classes(root: Path) -> tuple[str, ...]:
    classes = tuple(sorted(p.name for p in root.iterdir()
                           if p.is_dir() and any((p / s).is_dir() for s in SPLITS)))
    if not classes:
        raise ValueError(f"root: {str(root)!r} holds no <class>/<split>/ folders "
                         "(expected the layout of the official ModelNet10/40 zip)")
    return classes


def shapes(split: str, *, root: str | os.PathLike | None = None,
           classes: Sequence[str] | None = None, names: Sequence[str] | None = None) -> list[Shape]:
    """The shapes of a split, sorted by class and file name.

    Without ``root`` the registered ModelNet10 subset (80 train / 25 test per class) is
    listed from ``data/modelnet10/SOURCE.md`` (no decompression).  With ``root`` a full
    ModelNet10/40 folder tree ``<root>/<class>/<split>/<class>_NNNN.off`` (the layout of the
    official zip) is listed; its classes are its sorted class folders, and each file is hashed.

    .. math:: \\text{label}(s) = \\operatorname{index}(\\text{class}(s), \\text{classes})

    Parameters
    ----------
    split : {"train", "test"}
    root : path-like, optional
        A ModelNet folder tree (the folder holding the class folders).
    classes : sequence of str, optional
        Keep only these classes (labels keep their index in the full class list).
    names : sequence of str, optional
        Keep only these shapes (file stems such as ``"chair_0890"``).

    Returns
    -------
    list of Shape

    Raises
    ------
    ValueError
        If ``split``, a class name or a shape name is unknown, or ``root`` has no ModelNet
        layout.

    Thesis: §4.4.1 (ModelNet10: the official train/test split)
    """
    _check_split(split)
    if root is None:
        table = _archive_table()
        rows = [s for s in table if s.member.split("/")[2] == split]
        known = CLASSES
    else:
        base = Path(root)
        if not base.is_dir():
            raise ValueError(f"root: {str(base)!r} is not a folder")
        known = _folder_classes(base)
        rows = []
        for label, cls in enumerate(known):
            for f in sorted((base / cls / split).glob("*.off")):
                rows.append(Shape(f.stem, cls, label, str(f.resolve()), _data.sha256_file(f),
                                  f.stat().st_size, in_archive=False))
    if classes is not None:
        unknown = [c for c in classes if c not in known]
        if unknown:
            raise ValueError(f"classes: {unknown} not among {list(known)}")
        rows = [s for s in rows if s.cls in classes]
    if names is not None:
        missing = sorted(set(names) - {s.name for s in rows})
        if missing:
            raise ValueError(f"names: {missing[:5]} not in the {split} split"
                             + (f" of classes {list(classes)}" if classes is not None else ""))
        rows = [s for s in rows if s.name in set(names)]
    return sorted(rows, key=lambda s: (s.label, s.name))


def _verified_bytes(shape: Shape, raw: bytes) -> bytes:
    found = hashlib.sha256(raw).hexdigest()
    if found != shape.sha256 or len(raw) != shape.size:
        raise _data.CorruptDataError(
            f"{shape.member}: expected sha256 {shape.sha256} ({shape.size} bytes), found "
            f"{found} ({len(raw)} bytes)")
    return raw


def read_member(items: Iterable[Shape]) -> Iterator[tuple[Shape, bytes]]:
    """Yield ``(shape, bytes)`` for the given shapes, each verified against its sha256.

    Archive members are read in one sequential pass over the ``.tar.xz`` (random access into
    an xz stream would decompress it again for every member); the registered archive itself
    is verified once per process by :func:`thesislib.data.path`.  Folder-tree files are read
    directly.  The order of the output is the archive's order, not the input's.

    .. math:: \\operatorname{sha256}(\\text{bytes}) = \\text{sha256 of record}

    Parameters
    ----------
    items : iterable of Shape

    Returns
    -------
    iterator of (Shape, bytes)

    Raises
    ------
    thesislib.data.CorruptDataError
        If a member's bytes do not match its recorded sha256.
    ValueError
        If a requested member is not in the archive.

    Thesis: §4.4.1 (the ModelNet10 meshes)
    """
    wanted: dict[str, list[Shape]] = {}
    for s in items:
        if s.in_archive:
            wanted.setdefault(s.member, []).append(s)
        else:
            raw = Path(s.member).read_bytes()
            yield s, _verified_bytes(s, raw)
    if not wanted:
        return
    with tarfile.open(_data.modelnet10_archive(), "r|xz") as tf:
        for info in tf:
            group = wanted.pop(info.name, None)
            if group is None:
                continue
            raw = tf.extractfile(info).read()
            for s in group:
                yield s, _verified_bytes(s, raw)
            if not wanted:
                break
    if wanted:
        raise ValueError(f"read_member: not in {ARCHIVE}: {sorted(wanted)[:5]}")


# ----------------------------------------------------------------------------- OFF parsing
_FUSED = re.compile(rb"^\s*OFF\s*(?=[-+\d])")


def _off_error(name: str, what: str) -> ValueError:
    return ValueError(f"load_off: {name}: {what}")


def _off_lines(raw: bytes, name: str) -> list[bytes]:
    lines = []
    for line in raw.splitlines():
        line = line.split(b"#", 1)[0].strip()
        if line:
            lines.append(line)
    if not lines:
        raise _off_error(name, "empty file (expected an 'OFF' header)")
    head = lines[0]
    if head.upper() == b"OFF":
        lines = lines[1:]
    elif _FUSED.match(head.upper()):                 # 'OFF3514 3546 0' (ModelNet's fused header)
        lines[0] = head[3:].strip()
    else:
        raise _off_error(name, f"first line must be 'OFF', got {head[:40]!r}")
    return lines


def _triangulate(face_lines: list[bytes], n_v: int, name: str, first_line: int) -> np.ndarray:
    tokens = b" ".join(face_lines).split()
    n_f = len(face_lines)
    if len(tokens) == 4 * n_f:                         # fast path: all triangles, no colours
        try:
            arr = np.array(tokens, dtype=np.int64).reshape(n_f, 4)
        except ValueError:
            arr = None
        if arr is not None and np.all(arr[:, 0] == 3):
            faces = arr[:, 1:]
            return _check_indices(faces, n_v, name)
    tris = []
    for i, line in enumerate(face_lines):
        parts = line.split()
        try:
            k = int(parts[0])
            idx = [int(t) for t in parts[1:1 + k]]
        except ValueError:
            raise _off_error(name, f"line {first_line + i}: face must be 'k i_1 ... i_k', "
                             f"got {line[:60]!r}") from None
        if k < 3 or len(idx) != k:
            raise _off_error(name, f"line {first_line + i}: face needs k >= 3 and k indices, "
                             f"got {line[:60]!r}")
        tris.extend((idx[0], idx[j], idx[j + 1]) for j in range(1, k - 1))   # fan
    return _check_indices(np.asarray(tris, dtype=np.int64).reshape(-1, 3), n_v, name)


def _check_indices(faces: np.ndarray, n_v: int, name: str) -> np.ndarray:
    if faces.size and (faces.min() < 0 or faces.max() >= n_v):
        raise _off_error(name, f"face indices must lie in [0, {n_v}), got "
                         f"[{faces.min()}, {faces.max()}]")
    return faces


def load_off(source: bytes | str | os.PathLike, name: str | None = None) -> trimesh.Trimesh:
    """Parse an ASCII OFF mesh (ModelNet's format) into a triangle mesh.

    Handles the fused headers of ModelNet (``OFF3514 3546 0``), comments and blank lines, and
    fan-triangulates polygons, :math:`(i_1, \\dots, i_k) \\mapsto \\{(i_1, i_j, i_{j+1})\\}_{j=2}^{k-1}`.
    Vertices are kept as given (ModelNet's raw units and pose).

    Parameters
    ----------
    source : bytes or path-like
        The file's bytes, or a path.
    name : str, optional
        Name used in error messages (default: the path, or ``"<bytes>"``).

    Returns
    -------
    trimesh.Trimesh
        Vertices ``(n_v, 3)`` float64, faces ``(n_t, 3)`` int64 (not processed or merged).

    Raises
    ------
    ValueError
        Naming the file: a missing header, counts that do not match the lines that follow,
        non-numeric or non-finite vertex coordinates, face indices out of range, or a mesh
        without vertices or faces.
    TypeError
        If ``source`` is neither bytes nor a path.

    Thesis: §4.4.1 (ModelNet meshes as input)
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        raw, name = bytes(source), name or "<bytes>"
    elif isinstance(source, (str, os.PathLike)):
        raw, name = Path(source).read_bytes(), name or str(source)
    else:
        raise TypeError(f"load_off: source must be bytes or a path, got {type(source).__name__}")
    lines = _off_lines(raw, name)
    if not lines:
        raise _off_error(name, "no counts line 'n_vertices n_faces n_edges' after the header")
    try:
        counts = [int(t) for t in lines[0].split()]
    except ValueError:
        raise _off_error(name, f"counts line must be integers, got {lines[0][:60]!r}") from None
    if len(counts) < 2 or min(counts[:2]) < 0:
        raise _off_error(name, f"counts line must be 'n_vertices n_faces [n_edges]', got "
                         f"{lines[0][:60]!r}")
    n_v, n_f = counts[0], counts[1]
    if n_v == 0 or n_f == 0:
        raise _off_error(name, f"empty mesh ({n_v} vertices, {n_f} faces)")
    body = lines[1:]
    if len(body) != n_v + n_f:
        raise _off_error(name, f"header announces {n_v} vertices + {n_f} faces = {n_v + n_f} "
                         f"lines, found {len(body)}")
    try:
        verts = np.array(b" ".join(body[:n_v]).split(), dtype=np.float64)
    except ValueError:
        raise _off_error(name, "vertex lines must hold numbers") from None
    if verts.size != 3 * n_v:
        raise _off_error(name, f"vertex lines must hold 3 coordinates each ({3 * n_v} numbers), "
                         f"found {verts.size}")
    verts = verts.reshape(n_v, 3)
    if not np.isfinite(verts).all():
        bad = int(np.flatnonzero(~np.isfinite(verts).all(axis=1))[0])
        raise _off_error(name, f"vertex {bad} is not finite: {verts[bad].tolist()}")
    faces = _triangulate(body[n_v:], n_v, name, first_line=n_v + 2)
    if len(faces) == 0:
        raise _off_error(name, "no triangles")
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


def load_shape(shape: Shape) -> trimesh.Trimesh:
    """Read and parse one shape (sha256-verified).

    .. math:: \\mathcal{M} = \\texttt{load\\_off}(\\text{bytes}(s))

    Parameters
    ----------
    shape : Shape

    Returns
    -------
    trimesh.Trimesh

    Raises
    ------
    ValueError, thesislib.data.CorruptDataError
        As :func:`load_off` and :func:`read_member`.

    Thesis: §4.4.1 (ModelNet meshes as input)
    """
    for s, raw in read_member([shape]):
        return load_off(raw, s.member)
    raise ValueError(f"load_shape: {shape.member} not found")  # pragma: no cover


# ----------------------------------------------------------------------------- rotations
def up_rotation(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (radians) about the up axis z (right-handed).

    .. math:: R_z(\\theta) = \\begin{pmatrix} \\cos\\theta & -\\sin\\theta & 0 \\\\
              \\sin\\theta & \\cos\\theta & 0 \\\\ 0 & 0 & 1 \\end{pmatrix}

    Multiples of 90 degrees are returned exactly (entries in {-1, 0, 1}).

    Parameters
    ----------
    angle : float
        :math:`\\theta` in radians.

    Returns
    -------
    ndarray, shape (3, 3), float64

    Thesis: §4.4.1 (rotations around the z-axis)
    """
    quarter = angle / (np.pi / 2)
    if abs(quarter - round(quarter)) < 1e-12:
        c, s = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)][int(round(quarter)) % 4]
    else:
        c, s = float(np.cos(angle)), float(np.sin(angle))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotations_about_up(n: int) -> list[np.ndarray]:
    """The ``n`` uniform rotations about z used as augmentation, :math:`R_z(2\\pi k / n)`.

    .. math:: \\{R_z(2\\pi k / n) : k = 0, \\dots, n - 1\\}

    Parameters
    ----------
    n : int
        Number of rotations (>= 1); ``n = 1`` is the identity only.

    Returns
    -------
    list of ndarray, shape (3, 3)

    Raises
    ------
    ValueError
        If ``n`` is not a positive int.

    Thesis: §4.4.1 (10 uniformly rotated versions around the z-axis)
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"rotations: must be a positive int, got {n!r}")
    return [up_rotation(2 * np.pi * k / n) for k in range(int(n))]


def _as_quat(q, name: str) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"{name}: needs shape (..., 4) (w, x, y, z), got {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError(f"{name}: contains non-finite values")
    return q


def quat_multiply(q1, q2) -> np.ndarray:
    """Hamilton product of quaternions ``(w, x, y, z)``; rotation by ``q2`` then ``q1``.

    .. math:: q_1 q_2 = (w_1 w_2 - \\mathbf{v}_1\\cdot\\mathbf{v}_2,\\;
              w_1 \\mathbf{v}_2 + w_2 \\mathbf{v}_1 + \\mathbf{v}_1 \\times \\mathbf{v}_2),
              \\qquad R(q_1 q_2) = R(q_1) R(q_2)

    Parameters
    ----------
    q1, q2 : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)

    Raises
    ------
    ValueError
        On a wrong shape or non-finite values.

    Thesis: §4.4.2 (rotations as unit quaternions)
    """
    q1, q2 = _as_quat(q1, "q1"), _as_quat(q2, "q2")
    w1, v1 = q1[..., :1], q1[..., 1:]
    w2, v2 = q2[..., :1], q2[..., 1:]
    w = w1 * w2 - np.sum(v1 * v2, axis=-1, keepdims=True)
    v = w1 * v2 + w2 * v1 + np.cross(v1, v2)
    return np.concatenate([w, v], axis=-1)


def quat_conjugate(q) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion), :math:`\\bar q = (w, -\\mathbf{v})`.

    .. math:: \\bar q = (w, -x, -y, -z), \\qquad q \\bar q = |q|^2 (1, 0, 0, 0)

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)

    Raises
    ------
    ValueError
        On a wrong shape or non-finite values.

    Thesis: §4.4.2 (rotations as unit quaternions)
    """
    q = _as_quat(q, "q")
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_from_euler(angles, *, degrees: bool = False) -> np.ndarray:
    """Unit quaternion of the rotation :math:`R = R_z(\\gamma) R_y(\\beta) R_x(\\alpha)`.

    The rotation about x by :math:`\\alpha` is applied first, then y by :math:`\\beta`,
    then z by :math:`\\gamma` (extrinsic x-y-z, fixed axes).  The result has :math:`w \\ge 0`.

    .. math:: q = q_z(\\gamma)\\, q_y(\\beta)\\, q_x(\\alpha), \\qquad
              q_a(\\theta) = (\\cos\\tfrac{\\theta}{2}, \\sin\\tfrac{\\theta}{2}\\, \\mathbf{e}_a)

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        :math:`(\\alpha, \\beta, \\gamma)`.
    degrees : bool
        Angles in degrees instead of radians.

    Returns
    -------
    ndarray, shape (..., 4)
        ``(w, x, y, z)``.

    Raises
    ------
    ValueError
        If the last axis is not 3 or an angle is not finite.

    Thesis: §4.4.2 (random rotations around each axis, converted to unit quaternions)
    """
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1:] != (3,) or not np.isfinite(a).all():
        raise ValueError(f"angles: needs finite values of shape (..., 3), got shape {a.shape}")
    if degrees:
        a = np.deg2rad(a)
    half = a / 2
    c, s = np.cos(half), np.sin(half)
    zero = np.zeros_like(c[..., 0])
    qx = np.stack([c[..., 0], s[..., 0], zero, zero], -1)
    qy = np.stack([c[..., 1], zero, s[..., 1], zero], -1)
    qz = np.stack([c[..., 2], zero, zero, s[..., 2]], -1)
    q = quat_multiply(qz, quat_multiply(qy, qx))
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first).

    .. math:: R(q) = \\begin{pmatrix}
              1 - 2(y^2 + z^2) & 2(xy - wz) & 2(xz + wy) \\\\
              2(xy + wz) & 1 - 2(x^2 + z^2) & 2(yz - wx) \\\\
              2(xz - wy) & 2(yz + wx) & 1 - 2(x^2 + y^2) \\end{pmatrix},
              \\qquad R(q) = R(-q)

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 3, 3)

    Raises
    ------
    ValueError
        On a wrong shape, non-finite values or a zero quaternion.

    Thesis: §4.4.2 (rotations as unit quaternions)
    """
    q = _as_quat(q, "q")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError("q: the zero quaternion is not a rotation")
    w, x, y, z = np.moveaxis(q / norm, -1, 0)
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def matrix_to_quat(rot) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)``, :math:`w \\ge 0`, of a rotation matrix (Shepperd's method).

    .. math:: w = \\tfrac12 \\sqrt{1 + \\operatorname{tr} R}, \\quad
              \\mathbf{v} = \\frac{1}{4w} (R_{32} - R_{23}, R_{13} - R_{31}, R_{21} - R_{12})

    (the largest of the four diagonal combinations is used for numerical stability).

    Parameters
    ----------
    rot : array_like, shape (3, 3)

    Returns
    -------
    ndarray, shape (4,)

    Raises
    ------
    ValueError
        If ``rot`` is not a rotation (orthogonal with determinant 1, tolerance 1e-6).

    Thesis: §4.4.2 (rotations as unit quaternions)
    """
    r = np.asarray(rot, dtype=np.float64)
    if r.shape != (3, 3) or not np.isfinite(r).all() \
            or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or not np.linalg.det(r) > 0:
        raise ValueError(f"rot: needs a 3x3 rotation matrix, got {np.array2string(r, precision=3)}")
    t = np.trace(r)
    cand = np.array([t, r[0, 0], r[1, 1], r[2, 2]])
    i = int(np.argmax(cand))
    if i == 0:
        w = np.sqrt(1 + t) / 2
        q = [w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w)]
    else:
        j, k = (i % 3) + 1, ((i + 1) % 3) + 1          # cyclic successors among x, y, z (1-based)
        a, b, c = i - 1, j - 1, k - 1
        v = np.zeros(3)
        v[a] = np.sqrt(1 + r[a, a] - r[b, b] - r[c, c]) / 2
        v[b] = (r[b, a] + r[a, b]) / (4 * v[a])
        v[c] = (r[c, a] + r[a, c]) / (4 * v[a])
        w = (r[c, b] - r[b, c]) / (4 * v[a])
        q = [w, *v]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def angular_error(q1, q2, *, degrees: bool = False):
    """Rotation angle between two orientations given as unit quaternions (Eq. 4.15).

    .. math:: \\phi = \\arccos\\big(2 \\langle q_1, q_2 \\rangle^2 - 1\\big)
              = 2 \\arccos |\\langle q_1, q_2 \\rangle|

    The thesis's OCR prints :math:`2\\langle q_1, q_2\\rangle - 1`; the square is required
    (``q`` and ``-q`` are the same rotation, and for :math:`q_1 = q_2` the angle must be 0).
    Inputs are normalised first; the cosine is clipped to [-1, 1] against round-off.
    Works on numpy arrays and on torch tensors (then differentiable, in torch).

    Parameters
    ----------
    q1, q2 : array_like or Tensor, shape (..., 4)
        ``(w, x, y, z)``; broadcast against each other.
    degrees : bool
        Return degrees instead of radians.

    Returns
    -------
    ndarray or Tensor, shape (...)
        :math:`\\phi \\in [0, \\pi]`.

    Raises
    ------
    ValueError
        If the last axis is not 4.

    Thesis: §4.4.2, Eq. (4.15)
    """
    if isinstance(q1, torch.Tensor) or isinstance(q2, torch.Tensor):
        q1, q2 = torch.as_tensor(q1), torch.as_tensor(q2)
        if q1.shape[-1] != 4 or q2.shape[-1] != 4:
            raise ValueError(f"q1, q2: need shape (..., 4), got {tuple(q1.shape)}, {tuple(q2.shape)}")
        dot = (torch.nn.functional.normalize(q1, dim=-1) * torch.nn.functional.normalize(q2, dim=-1)).sum(-1)
        phi = torch.arccos((2 * dot * dot - 1).clamp(-1.0, 1.0))
        return torch.rad2deg(phi) if degrees else phi
    q1, q2 = _as_quat(q1, "q1"), _as_quat(q2, "q2")
    dot = np.sum(q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
                 * q2 / np.linalg.norm(q2, axis=-1, keepdims=True), axis=-1)
    phi = np.arccos(np.clip(2 * dot * dot - 1, -1.0, 1.0))
    return np.rad2deg(phi) if degrees else phi


def random_orientations(n: int, seed: int, max_angle: float = 15.0) -> np.ndarray:
    """``n`` random orientations: Euler angles uniform in ±max_angle per axis, as unit quaternions.

    .. math:: \\alpha, \\beta, \\gamma \\sim \\mathcal{U}[-a, a], \\qquad
              q = q_z(\\gamma) q_y(\\beta) q_x(\\alpha)

    Parameters
    ----------
    n : int
        Number of rotations.
    seed : int
        Seed of ``numpy.random.default_rng``.
    max_angle : float
        :math:`a` in degrees (the thesis: 15).

    Returns
    -------
    ndarray, shape (n, 4)

    Raises
    ------
    ValueError
        If ``n < 0`` or ``max_angle`` is not in [0, 180].

    Thesis: §4.4.2 (10 samples per model, random rotations within ±15° around each axis)
    """
    if n < 0 or not 0 <= max_angle <= 180:
        raise ValueError(f"random_orientations: need n >= 0 and max_angle in [0, 180], got {n}, {max_angle}")
    rng = np.random.default_rng(seed)
    return quat_from_euler(rng.uniform(-max_angle, max_angle, size=(n, 3)), degrees=True)


# ----------------------------------------------------------------------------- voxelization
def _check_res(resolution, name: str = "resolution") -> int:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) \
            or resolution < 8 or resolution % 8:
        raise ValueError(f"{name}: must be a positive multiple of 8 (8, 16, ..., 256), got {resolution!r}")
    return int(resolution)


def _rotation_matrix(rotation) -> np.ndarray | None:
    if rotation is None:
        return None
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape == (4,):
        return quat_to_matrix(r)
    if r.shape != (3, 3) or not np.isfinite(r).all():
        raise ValueError(f"rotation: needs a 3x3 matrix or a quaternion (4,), got shape {r.shape}")
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or not np.linalg.det(r) > 0:
        raise ValueError("rotation: the matrix is not a rotation (R R^T = I, det R = 1)")
    return r


def _prepared(mesh: trimesh.Trimesh, rotation) -> trimesh.Trimesh:
    """Referenced vertices only (OctNet's bounding box is over face corners), rotated."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"mesh: needs a trimesh.Trimesh, got {type(mesh).__name__}")
    faces = np.asarray(mesh.faces, dtype=np.int64)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    if faces.size == 0 or verts.size == 0:
        raise ValueError("mesh: has no triangles")
    used, inverse = np.unique(faces.ravel(), return_inverse=True)
    verts = verts[used]
    if not np.isfinite(verts).all():
        raise ValueError("mesh: has non-finite vertex coordinates")
    r = _rotation_matrix(rotation)
    if r is not None:
        verts = verts @ r.T
    if not np.ptp(verts, axis=0).max() > 0:
        raise ValueError("mesh: is degenerate (all vertices coincide)")
    return trimesh.Trimesh(vertices=verts, faces=inverse.reshape(-1, 3), process=False)


def voxelize(mesh: trimesh.Trimesh, resolution: int, rotation=None,
             padding: float = PADDING, normalize: bool = True) -> np.ndarray:
    """Surface occupancy of a mesh in an ``R^3`` grid, as OctNet's ``create_from_off``.

    The mesh is rotated (``v -> R v``), its bounding box centred and scaled so that the longest
    side spans :math:`R(1-p)` voxels, and every voxel that a triangle meets is occupied:

    .. math::

        v' = \\frac{R}{2} + \\frac{R(1-p)}{\\max_a (b_{\\max} - b_{\\min})_a}
             \\Big(R v - \\frac{b_{\\min} + b_{\\max}}{2}\\Big), \\qquad
        \\mathrm{occ}[d, h, w] = 1 \\iff \\mathcal{M}' \\cap [w, w+1]\\times[h, h+1]\\times[d, d+1] \\ne \\emptyset

    with the box :math:`[b_{\\min}, b_{\\max}]` of the rotated corners and closed voxels.
    The coordinates :math:`v'` are snapped to multiples of :math:`R\\,2^{-30}` around the
    centre (:data:`SNAP_BITS`) so that round-off cannot flip a voxel on a face: the grid is
    then invariant to the mesh's scale and translation and equivariant to 90-degree rotations
    about z (``np.rot90(occ, k, axes=(2, 1))`` for :math:`R_z(k\\pi/2)`) unless a coordinate
    falls within round-off of a rounding boundary of that lattice.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any pose and scale (e.g. ModelNet's raw units).
    resolution : int
        :math:`R`, a multiple of 8 (8 ... 256).
    rotation : ndarray (3, 3) or quaternion (4,), optional
        Applied to the vertices before normalisation.
    padding : float
        :math:`p` (default 1/16, the thesis's 32^3 -> 30^3).
    normalize : bool
        Scale into the grid as above (OctNet's ``rescale``); with ``False`` the (rotated)
        vertices are taken as grid coordinates ``(x, y, z)`` in voxel units and must lie in
        :math:`[0, R]^3`.

    Returns
    -------
    ndarray of bool, shape (R, R, R)
        Indexed ``[d, h, w] = [z, y, x]`` (OctNet's layout; the up axis z first).

    Raises
    ------
    ValueError
        If ``resolution`` is not a multiple of 8, ``rotation`` is not a rotation, the mesh
        is empty, non-finite or degenerate, or (``normalize=False``) it does not fit the grid.
    TypeError
        If ``mesh`` is not a :class:`trimesh.Trimesh`.

    Thesis: §4.4.1 (occupancy grids, 1/16 padding)
    """
    resolution = _check_res(resolution)
    prepared = _prepared(mesh, rotation)
    if normalize:
        prepared = normalize_mesh(prepared, resolution, padding)
        verts = _snap(np.asarray(prepared.vertices), resolution)
    else:
        verts = np.asarray(prepared.vertices)
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        if lo.min() < 0 or hi.max() > resolution:
            raise ValueError(f"mesh: does not fit the grid: its bounding box {np.round(lo, 4).tolist()}"
                             f" .. {np.round(hi, 4).tolist()} is not inside [0, {resolution}]^3 "
                             "(normalize=False takes vertices as grid coordinates)")
    occ = voxelize_triangles(verts[np.asarray(prepared.faces)], resolution, closed=True)
    return np.ascontiguousarray(occ.transpose(2, 1, 0))


def _snap(verts: np.ndarray, resolution: int) -> np.ndarray:
    """Round grid coordinates to the lattice ``R/2 + R 2^-SNAP_BITS Z`` (see :data:`SNAP_BITS`)."""
    quantum = resolution / 2.0 ** SNAP_BITS
    return resolution / 2.0 + np.round((verts - resolution / 2.0) / quantum) * quantum


def _maxpool2(occ: np.ndarray) -> np.ndarray:
    r = occ.shape[0] // 2
    return occ.reshape(r, 2, r, 2, r, 2).any(axis=(1, 3, 5))


def voxelize_pyramid(mesh: trimesh.Trimesh, resolutions: Sequence[int], rotation=None,
                     padding: float = PADDING) -> dict[int, np.ndarray]:
    """Occupancy at several resolutions from one voxelization at the finest one.

    The normalised coordinates at :math:`R/2` are exactly half those at :math:`R`, and a
    triangle meets a closed voxel of side 2 iff it meets one of its eight sub-voxels, so

    .. math:: \\mathrm{occ}_{R/2}[i, j, k] = \\max_{a, b, c \\in \\{0, 1\\}}
              \\mathrm{occ}_R[2i + a, 2j + b, 2k + c]

    (checked against :func:`voxelize` in the tests).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    resolutions : sequence of int
        Multiples of 8 that are the finest one divided by powers of 2.
    rotation, padding
        As :func:`voxelize`.

    Returns
    -------
    dict of int to ndarray of bool
        ``{R: occupancy (R, R, R)}``.

    Raises
    ------
    ValueError
        If a resolution is invalid or not the finest one over a power of 2; as :func:`voxelize`.

    Thesis: §4.4.1 (occupancy grids at 8^3 ... 256^3)
    """
    res = sorted({_check_res(r, "resolutions") for r in resolutions}, reverse=True)
    if not res:
        raise ValueError("resolutions: needs at least one resolution")
    top = res[0]
    for r in res:
        ratio = top // r
        if top % r or ratio & (ratio - 1):
            raise ValueError(f"resolutions: {r} is not {top} over a power of 2")
    out = {top: voxelize(mesh, top, rotation, padding)}
    cur = out[top]
    while cur.shape[0] > res[-1]:
        cur = _maxpool2(cur)
        if cur.shape[0] in res:
            out[cur.shape[0]] = cur
    return out


def _to_octree(occ: np.ndarray) -> fast.GridOctree:
    return fast.from_occupancy(torch.from_numpy(occ[None]))


def octree(mesh: trimesh.Trimesh, resolution: int, rotation=None,
           padding: float = PADDING) -> fast.GridOctree:
    """The grid-octree input of OctNet for a mesh: occupied voxels at the finest level.

    .. math:: O_\\ell = \\mathrm{occ}[\\ell] \\text{ for finest leaves}, \\quad O_\\ell = 0
              \\text{ for the coarse cells of free space}

    Parameters
    ----------
    mesh, resolution, rotation, padding
        As :func:`voxelize`.

    Returns
    -------
    thesislib.octree.fast.GridOctree
        Grid ``(1, R/8, R/8, R/8)``, one float32 channel.

    Raises
    ------
    ValueError, TypeError
        As :func:`voxelize`.

    Thesis: §4.4.1 (grid-octree input: occupied voxels at the finest resolution)
    """
    return _to_octree(voxelize(mesh, resolution, rotation, padding))


def preprocess(mesh: trimesh.Trimesh, resolution: int) -> fast.GridOctree:
    """The exact input pipeline of training, for a mesh in any pose and scale.

    Normalisation into the grid with 1/16 padding, closed-voxel surface occupancy, grid-octree
    (:func:`octree` with ``rotation=None``); ``classify()`` uses this for new meshes.

    .. math:: \\mathcal{M} \\mapsto O = \\texttt{from\\_occupancy}(\\mathrm{occ}_R(\\mathcal{M}))

    Parameters
    ----------
    mesh : trimesh.Trimesh
        ModelNet's raw units or any other; z is taken as up.
    resolution : int
        Multiple of 8.

    Returns
    -------
    thesislib.octree.fast.GridOctree
        Grid ``(1, R/8, R/8, R/8)``.

    Raises
    ------
    ValueError, TypeError
        As :func:`voxelize`.

    Thesis: §4.4.1
    """
    return octree(mesh, resolution)


def point_cloud_octree(points, features=None, resolution: int = 64, *, normalize: bool = True,
                       padding: float = PADDING) -> fast.GridOctree:
    """Grid-octree of a point cloud, as OctNet's ``create_from_pc``: averaged features per voxel.

    With ``normalize`` the points are scaled into the grid like meshes (bounding box centred,
    longest side :math:`R(1-p)`); otherwise ``(x, y, z)`` are grid coordinates in
    :math:`[0, R)^3`.  Voxel ``[d, h, w] = [\\lfloor z \\rfloor, \\lfloor y \\rfloor, \\lfloor x \\rfloor]``
    (the layout of :func:`voxelize`) holds the mean feature of its points
    (:func:`thesislib.octree.fast.from_points`).

    .. math:: O_v = \\frac{1}{|P_v|} \\sum_{p \\in P_v} f_p

    Parameters
    ----------
    points : array_like, shape (P, 3)
        ``(x, y, z)``, finite.
    features : array_like, shape (P, C), optional
        Per-point features (default: ones, C = 1), finite.
    resolution : int
        Multiple of 8.
    normalize : bool
    padding : float

    Returns
    -------
    thesislib.octree.fast.GridOctree
        Grid ``(1, R/8, R/8, R/8)``.

    Raises
    ------
    ValueError
        Naming the argument: wrong shapes, no points, NaN/inf (with the first bad index),
        points outside the grid (``normalize=False``), a degenerate cloud, a bad resolution.

    Thesis: §4.4.3 (point clouds as grid-octree input)
    """
    resolution = _check_res(resolution)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points: needs shape (P, 3) with P >= 1, got {pts.shape}")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"points: {int(bad.sum())} points are not finite, e.g. point {i} = {pts[i].tolist()}")
    feats = np.ones((len(pts), 1), np.float32) if features is None else np.asarray(features)
    if feats.ndim != 2 or feats.shape[0] != len(pts):
        raise ValueError(f"features: needs shape ({len(pts)}, C), got {feats.shape}")
    if not np.isfinite(feats).all():
        raise ValueError("features: contains NaN or inf")
    if normalize:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        extent = float(np.max(hi - lo))
        if not extent > 0:
            raise ValueError("points: all points coincide; the cloud cannot be scaled into the grid")
        grid = resolution / 2 + resolution * (1 - padding) / extent * (pts - (lo + hi) / 2)
        grid = np.minimum(grid, np.nextafter(resolution, 0))
    else:
        grid = pts
        out = ((grid < 0) | (grid >= resolution)).any(axis=1)
        if out.any():
            i = int(np.flatnonzero(out)[0])
            raise ValueError(f"points: {int(out.sum())} points lie outside the grid [0, {resolution})^3, "
                             f"e.g. point {i} = {grid[i].tolist()}")
    feats_t = torch.as_tensor(np.ascontiguousarray(feats))
    r8 = resolution // 8
    return fast.from_points(torch.from_numpy(np.ascontiguousarray(grid[:, ::-1])), feats_t, (r8, r8, r8))


# ----------------------------------------------------------------------------- cache
def default_cache_dir() -> Path:
    """Folder of the octree cache: ``$THESISLIB_CACHE`` or ``~/.cache/thesislib/modelnet``.

    .. math:: \\text{dir} = \\texttt{\\$THESISLIB\\_CACHE} \\text{ if set, else }
              \\texttt{\\textasciitilde/.cache/thesislib/modelnet}

    Returns
    -------
    pathlib.Path

    Thesis: §4.4.1 (pre-computed grid-octrees, as OctNet's ``.oc`` files)
    """
    env = os.environ.get("THESISLIB_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "thesislib" / "modelnet"


def _rotation_key(rotation) -> str:
    r = _rotation_matrix(rotation)
    if r is None or np.array_equal(r, np.eye(3)):
        return "identity"
    return hashlib.sha256(np.ascontiguousarray(r + 0.0).tobytes()).hexdigest()[:32]


class OctreeCache:
    """Disk cache of built grid-octrees, keyed by mesh sha256, parameters and code version.

    An entry is an ``.npz`` with the trees (int32) and the leaf data (uint8, the occupancy is
    0/1, so the float32 data is restored bit-identically), written to a temporary file and
    moved into place with ``os.replace`` (atomic: a crash never leaves a half-written entry).
    An unreadable entry is rebuilt.  Below the folder lies a read-only layer, the shipped
    pack :data:`PACK` (occupancy bits of the sets :data:`PACK_SETS`, same keys, sha256-checked
    by :mod:`thesislib.data`): a key the folder lacks is taken from it, so those sets need no
    voxelization with an empty cache.  ``hits``, ``shipped_hits`` and ``builds`` count what
    happened.

    .. math:: \\text{key} = \\operatorname{sha256}(\\text{mesh sha256} \\,|\\, R \\,|\\, p \\,|\\,
              \\text{rotation} \\,|\\, \\text{code version})

    Parameters
    ----------
    root : path-like, optional
        Cache folder (default :func:`default_cache_dir`).
    shipped : bool
        Also read the shipped pack (default); False: only the folder (and builds).

    Thesis: §4.4.1 (pre-computed grid-octrees, as OctNet's ``.oc`` files)
    """

    def __init__(self, root: str | os.PathLike | None = None, shipped: bool = True):
        if not isinstance(shipped, bool):
            raise TypeError(f"shipped: needs a bool, got {type(shipped).__name__}")
        self.root = Path(root) if root is not None else default_cache_dir()
        self.shipped = shipped
        self.hits = 0
        self.shipped_hits = 0
        self.builds = 0

    def key(self, mesh_sha256: str, resolution: int, rotation=None, padding: float = PADDING) -> str:
        """Hex cache key of one octree (see the class docstring)."""
        if not isinstance(mesh_sha256, str) or not re.fullmatch(r"[0-9a-f]{64}", mesh_sha256):
            raise ValueError(f"mesh_sha256: needs 64 hex digits, got {mesh_sha256!r}")
        text = f"{mesh_sha256}|{_check_res(resolution)}|{float(padding)!r}|{_rotation_key(rotation)}|{CODE_VERSION}"
        return hashlib.sha256(text.encode()).hexdigest()

    def file(self, key: str) -> Path:
        """Location of an entry."""
        return self.root / key[:2] / f"{key}.npz"

    def __contains__(self, key: str) -> bool:
        return self.file(key).is_file() or (self.shipped and key in _shipped_pack())

    def load(self, key: str) -> fast.GridOctree | None:
        """The cached octree (folder first, then the shipped pack), or None if absent or unreadable."""
        f = self.file(key)
        if not f.is_file():
            occ = _shipped_pack().occupancy(key) if self.shipped else None
            if occ is None:
                return None
            self.shipped_hits += 1
            return _to_octree(occ)
        try:
            with np.load(f) as z:
                trees = torch.from_numpy(np.ascontiguousarray(z["trees"], dtype=np.int32))
                data = torch.from_numpy(z["data"].astype(np.float32)[:, None].copy())
                grid = tuple(int(g) for g in z["grid"])
            o = fast.make_octree(trees, data, grid)
        except Exception:            # truncated / foreign file: rebuild it
            return None
        self.hits += 1
        return o

    def store(self, key: str, o: fast.GridOctree) -> None:
        """Write an octree atomically (its data must be 0/1, one channel)."""
        d = o.data.detach()
        if d.shape[1] != 1 or not bool(((d == 0) | (d == 1)).all()):
            raise ValueError("OctreeCache.store: needs an occupancy octree (one channel, data 0/1)")
        with atomic_path(self.file(key)) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, trees=o.trees.numpy(), data=d[:, 0].numpy().astype(np.uint8),
                                grid=np.asarray(o.grid, dtype=np.int64))

    def get(self, mesh_sha256: str, resolution: int, rotation, build) -> fast.GridOctree:
        """Cached octree, or ``build()`` it, store it and return it."""
        key = self.key(mesh_sha256, resolution, rotation)
        o = self.load(key)
        if o is None:
            o = build()
            self.builds += 1
            self.store(key, o)
        return o


# ----------------------------------------------------------------------------- shipped pack
class _Pack:
    """Key -> occupancy lookup over the arrays of a pack file (``keys_R``, ``bits_R`` per R)."""

    def __init__(self, arrays: dict[str, np.ndarray] | None = None):
        self._where: dict[str, tuple[int, int]] = {}
        self._bits: dict[int, np.ndarray] = {}
        for name, keys in (arrays or {}).items():
            if not name.startswith("keys_"):
                continue
            r = int(name[5:])
            bits = arrays[f"bits_{r}"]
            if bits.shape != (len(keys), r ** 3 // 8) or bits.dtype != np.uint8:
                raise ValueError(f"{PACK}: bits_{r} has shape {bits.shape} {bits.dtype}, "
                                 f"expected ({len(keys)}, {r ** 3 // 8}) uint8")
            self._bits[r] = bits
            self._where.update((k.decode("ascii"), (r, i)) for i, k in enumerate(keys))

    def __contains__(self, key: str) -> bool:
        return key in self._where

    def __len__(self) -> int:
        return len(self._where)

    def occupancy(self, key: str) -> np.ndarray | None:
        if key not in self._where:
            return None
        r, i = self._where[key]
        return np.unpackbits(self._bits[r][i]).astype(bool).reshape(r, r, r)


@lru_cache(maxsize=1)
def _shipped_pack() -> _Pack:
    """The registered pack (sha256-verified once per process); empty if the file is absent."""
    try:
        f = _data.path(PACK)
    except (_data.MissingDataError, _data.UnknownDataError):
        return _Pack()
    with np.load(f) as z:
        return _Pack({k: z[k] for k in z.files if k.startswith(("keys_", "bits_"))})


def pack_items(sets: Sequence[tuple[str, str, int]] = PACK_SETS, seed: int = 0
               ) -> list[tuple[Shape, np.ndarray | None, int]]:
    r"""The (shape, rotation, resolution) items of ``(task, split, R)`` sets, as the Datasets list them.

    Classification: every shape of the split in its canonical pose; orientation: the
    :data:`ORIENTATION_CLASSES` shapes under their 10 seeded random rotations
    (:class:`ModelNetOctrees` with the same ``seed``).

    .. math:: \{(s, \text{rot}, R) : (s, \text{rot}) \in \text{items}(\text{task}, \text{split}),\;
              (\text{task}, \text{split}, R) \in \text{sets}\}

    Parameters
    ----------
    sets : sequence of (str, str, int)
        ``("classification" | "orientation", "train" | "test", R)``.
    seed : int
        Seed of the orientation rotations.

    Returns
    -------
    list of (Shape, ndarray (3, 3) or None, int)

    Raises
    ------
    ValueError
        On an unknown task or split or a bad resolution.

    Thesis: §4.4.1 (classification data), §4.4.2 (orientation data)
    """
    out = []
    for task, split, r in sets:
        if task not in ("classification", "orientation"):
            raise ValueError(f"sets: task must be 'classification' or 'orientation', got {task!r}")
        ori = task == "orientation"
        rows = shapes(split, classes=ORIENTATION_CLASSES if ori else None)
        r = _check_res(r, "sets")
        out.extend((it.shape, it.rotation, r) for it in _items(rows, split, None, ori, seed))
    return out


def _npz_member(zf, name: str, array: np.ndarray) -> None:
    import io
    import zipfile

    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(array), allow_pickle=False)
    info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    zf.writestr(info, buf.getvalue(), compresslevel=9)


def write_pack(out: str | os.PathLike, sets: Sequence[tuple[str, str, int]] = PACK_SETS,
               cache: OctreeCache | str | os.PathLike | None = None, progress: bool = True) -> dict:
    r"""Write the occupancy of every octree of ``sets`` into one ``.npz`` (the shipped :data:`PACK`).

    Each octree's occupancy grid (the finest-level leaves, :func:`thesislib.octree.fast.to_dense`
    of an entry of the cache) is stored as ``np.packbits`` of its ``[d, h, w]`` raster, under its
    :class:`OctreeCache` key: arrays ``keys_R`` (n,) ``S64`` and ``bits_R`` (n, R^3 / 8) uint8 per
    resolution, plus ``meta`` (JSON: code version, padding, sets).  Missing octrees are built
    first (:func:`build_cache`, into ``cache``, never from an existing pack); the zip members
    carry a fixed date, so the same sets and code give the same bytes; written atomically.

    .. math:: \text{bits}_R[i] = \operatorname{packbits}(\operatorname{vec}(\mathrm{occ}_R(s_i, \text{rot}_i)))

    Parameters
    ----------
    out : path-like
    sets : sequence of (str, str, int)
        As :func:`pack_items`.
    cache : OctreeCache or path-like, optional
        Where octrees are looked up and built (default :func:`default_cache_dir`).
    progress : bool

    Returns
    -------
    dict
        ``{R: number of octrees}``.

    Raises
    ------
    ValueError
        As :func:`pack_items` and :func:`build_cache`.

    Thesis: §4.4.1 (pre-computed grid-octrees, as OctNet's ``.oc`` files)
    """
    import json
    import zipfile

    root = cache.root if isinstance(cache, OctreeCache) else cache
    cache = OctreeCache(root, shipped=False)
    items = pack_items(sets)
    for r in sorted({r for _, _, r in items}):
        build_cache([(s, rot) for s, rot, rr in items if rr == r], [r], cache, progress=progress)
    keys: dict[int, list[bytes]] = {}
    bits: dict[int, list[np.ndarray]] = {}
    seen: set[str] = set()
    for s, rot, r in items:
        key = cache.key(s.sha256, r, rot)
        if key in seen:
            continue
        seen.add(key)
        o = cache.load(key)
        if o is None:                                   # pragma: no cover - built just above
            raise RuntimeError(f"write_pack: {s.member} at {r}^3 vanished from the cache")
        occ = fast.to_dense(o)[0, 0].numpy() > 0.5
        keys.setdefault(r, []).append(key.encode("ascii"))
        bits.setdefault(r, []).append(np.packbits(occ.ravel()))
    meta = dict(code_version=CODE_VERSION, padding=PADDING, sets=[list(x) for x in sets],
                layout="bits_R[i] = np.packbits(occupancy[d, h, w].ravel()); key as OctreeCache.key",
                command="python -m thesislib.octree.modelnet pack")
    out = Path(out)
    with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w") as zf:
        for r in sorted(keys):
            _npz_member(zf, f"keys_{r}", np.array(keys[r], dtype="S64"))
            _npz_member(zf, f"bits_{r}", np.stack(bits[r]))
        _npz_member(zf, "meta", np.array(json.dumps(meta, sort_keys=True)))
    _shipped_pack.cache_clear()
    return {r: len(v) for r, v in keys.items()}


# ----------------------------------------------------------------------------- batching
def batch_octrees(octrees: Sequence[fast.GridOctree]) -> fast.GridOctree:
    """Concatenate grid-octrees along the batch dimension N.

    Trees are stored in grid order ``((n D + d) H + h) W + w``, so the batch is the
    concatenation of the trees and of the leaf data; the leaf prefix sums are recomputed.

    .. math:: \\texttt{to\\_dense}(\\text{batch}) = \\operatorname{cat}_N(\\texttt{to\\_dense}(O_1), \\dots)

    Parameters
    ----------
    octrees : sequence of GridOctree
        Same (D, H, W) and channels C; any N each.

    Returns
    -------
    GridOctree
        Grid ``(sum N_i, D, H, W)``.

    Raises
    ------
    ValueError
        If the sequence is empty or grids, channels or dtypes differ.
    TypeError
        If an element is not a GridOctree.

    Thesis: §4.3.1.1 (a batch of N grids of shallow octrees)
    """
    octrees = list(octrees)
    if not octrees:
        raise ValueError("octrees: needs at least one GridOctree")
    for i, o in enumerate(octrees):
        if not isinstance(o, fast.GridOctree):
            raise TypeError(f"octrees[{i}]: needs a GridOctree, got {type(o).__name__}")
    first = octrees[0]
    for i, o in enumerate(octrees[1:], 1):
        if tuple(o.grid[1:]) != tuple(first.grid[1:]) or o.channels != first.channels \
                or o.data.dtype != first.data.dtype:
            raise ValueError(f"octrees[{i}]: grid {o.grid[1:]}, C={o.channels}, {o.data.dtype} differs "
                             f"from octrees[0]: {first.grid[1:]}, C={first.channels}, {first.data.dtype}")
    if len(octrees) == 1:
        return first
    trees = torch.cat([o.trees for o in octrees]).contiguous()
    data = torch.cat([o.data for o in octrees]).contiguous()
    grid = (sum(o.grid[0] for o in octrees),) + tuple(first.grid[1:])
    return fast.GridOctree(trees, data, fast._prefix_leafs(trees), grid)


def collate(batch):
    """DataLoader collate: a list of octrees, or of ``(octree, target)`` pairs, into one batch.

    .. math:: [(O_i, y_i)]_{i=1}^B \\mapsto (\\texttt{batch\\_octrees}(O_1, \\dots, O_B),
              \\operatorname{stack}(y_1, \\dots, y_B))

    Parameters
    ----------
    batch : list of GridOctree or list of (GridOctree, target)
        Targets: int labels (stacked to int64) or quaternions (stacked to float32 (B, 4)).

    Returns
    -------
    GridOctree or (GridOctree, Tensor)

    Raises
    ------
    ValueError, TypeError
        As :func:`batch_octrees`, or for mixed element kinds.

    Thesis: §4.4.1 (mini-batches of grid-octrees)
    """
    batch = list(batch)
    if batch and all(isinstance(b, fast.GridOctree) for b in batch):
        return batch_octrees(batch)
    if not batch or not all(isinstance(b, (tuple, list)) and len(b) == 2 for b in batch):
        raise TypeError("batch: needs a non-empty list of GridOctree or of (GridOctree, target) pairs")
    octs, targets = zip(*batch)
    if all(isinstance(t, (int, np.integer)) for t in targets):
        y = torch.as_tensor([int(t) for t in targets], dtype=torch.int64)
    else:
        y = torch.stack([torch.as_tensor(t, dtype=torch.float32) for t in targets])
    return batch_octrees(octs), y


# ----------------------------------------------------------------------------- dataset
@dataclass(frozen=True)
class _Item:
    shape: Shape
    rotation: np.ndarray | None       # 3x3 or None
    target: object                   # label int or quaternion (4,)


def _orientation_seed(seed: int, split: str, name: str) -> int:
    h = hashlib.sha256(f"{seed}|{split}|{name}".encode()).digest()
    return int.from_bytes(h[:8], "little")


def _items(shape_list: Sequence[Shape], split: str, rotations: int | None, orientation: bool,
           seed: int, n_orientations: int = 10, max_angle: float = 15.0) -> list[_Item]:
    """The (shape, rotation, target) items of a classification or orientation set."""
    if orientation:
        items = []
        for s in shape_list:
            qs = random_orientations(n_orientations, _orientation_seed(seed, split, s.name), max_angle)
            items.extend(_Item(s, quat_to_matrix(q), q.astype(np.float32)) for q in qs)
        return items
    rots = [None] if rotations is None else rotations_about_up(rotations)
    rots = [None if (r is not None and np.array_equal(r, np.eye(3))) else r for r in rots]
    return [_Item(s, r, s.label) for s in shape_list for r in rots]


def build_cache(items: Sequence[tuple[Shape, np.ndarray | None]], resolutions: Sequence[int],
                cache: OctreeCache, progress: bool = True, log=None) -> int:
    """Build every missing (shape, rotation, resolution) octree in one pass over the data.

    For each shape with a missing entry the mesh is read once (archive order), voxelized at the
    finest missing resolution and max-pooled down (:func:`voxelize_pyramid`); the octrees go to
    the cache atomically, so an interrupted build resumes where it stopped.

    .. math:: \\text{work} = \\{(s, R_{\\text{rot}}, R) : \\text{key}(s, R, R_{\\text{rot}}) \\notin \\text{cache}\\}

    Parameters
    ----------
    items : sequence of (Shape, rotation or None)
    resolutions : sequence of int
    cache : OctreeCache
    progress : bool
        Show a tqdm bar (on stderr).
    log : callable, optional
        Called with a line of text per built shape (timings).

    Returns
    -------
    int
        Number of octrees built.

    Raises
    ------
    ValueError
        As :func:`voxelize_pyramid` and :func:`load_off`.

    Thesis: §4.4.1 (pre-computed grid-octrees, as OctNet's ``create_data.py``)
    """
    resolutions = sorted({_check_res(r, "resolutions") for r in resolutions})
    todo: dict[str, list[tuple[Shape, np.ndarray | None, list[int]]]] = {}
    n_missing = 0
    for shape, rot in items:
        missing = [r for r in resolutions if cache.key(shape.sha256, r, rot) not in cache]
        if missing:
            todo.setdefault(shape.member, []).append((shape, rot, missing))
            n_missing += len(missing)
    if not n_missing:
        return 0
    from tqdm import tqdm

    bar = tqdm(total=n_missing, desc="modelnet octrees", unit="oct", disable=not progress,
               file=sys.stderr, mininterval=2.0)
    built = 0
    shapes_needed = [group[0][0] for group in todo.values()]
    for shape, raw in read_member(shapes_needed):
        mesh = load_off(raw, shape.member)
        for s, rot, missing in todo[shape.member]:
            t0 = time.perf_counter()
            top = max(missing)
            ladder = [r for r in missing if top % r == 0 and (top // r) & (top // r - 1) == 0]
            occs = voxelize_pyramid(mesh, ladder, rot)
            for r in missing:
                occ = occs[r] if r in occs else voxelize(mesh, r, rot)
                cache.store(cache.key(s.sha256, r, rot), _to_octree(occ))
                cache.builds += 1
                built += 1
                bar.update(1)
            if log is not None:
                log(f"{s.member} res={missing} {time.perf_counter() - t0:.3f}s")
    bar.close()
    return built


class ModelNetOctrees(torch.utils.data.Dataset):
    """ModelNet shapes as grid-octrees for a torch DataLoader (use :func:`collate`).

    Classification (``orientation=False``): items are (shape, k) for the ``rotations``
    uniform rotations :math:`R_z(2\\pi k / n)` about the up axis (``None``: the canonical pose
    only, which is what the thesis uses for the aligned ModelNet10; it rotates the unaligned
    ModelNet40 10 times), target = class label.  Orientation (``orientation=True``, §4.4.2):
    items are ``n_orientations`` random rotations per shape within ±``max_angle`` degrees per
    axis, drawn deterministically from ``(seed, split, shape name)``; target = the rotation's
    unit quaternion (float32 (4,), :math:`w \\ge 0`); by default only the class ``chair``.

    All octrees are built on construction (one pass over the archive, cached on disk by
    :class:`OctreeCache`), so ``__getitem__`` only reads the cache (or memory, with
    ``in_memory=True``).

    .. math:: \\text{item}_{s, k} = (\\texttt{octree}(\\mathcal{M}_s, R, \\text{rot}_k),\\; y_{s, k})

    Parameters
    ----------
    split : {"train", "test"}
    resolution : int
        Multiple of 8.
    rotations : int or None
        Number of uniform rotations about z (classification only).
    orientation : bool
        Orientation-estimation targets instead of labels.
    seed : int
        Seed of the orientation rotations.
    root : path-like, optional
        A full ModelNet10/40 folder tree instead of the registered subset.
    classes : sequence of str, optional
        Restrict to these classes (default: all; :data:`ORIENTATION_CLASSES` for orientation).
    names : sequence of str, optional
        Restrict to these shapes (file stems).
    n_orientations : int
        Random rotations per shape for orientation (the thesis: 10).
    max_angle : float
        Degrees (the thesis: 15).
    cache : OctreeCache or path-like, optional
    in_memory : bool
        Keep the loaded octrees in memory after the first access.
    progress : bool
        tqdm bar while building.

    Raises
    ------
    ValueError
        On an unknown split/class, a bad resolution, or ``rotations`` with ``orientation``.

    Thesis: §4.4.1 (classification data, rotations about z), §4.4.2 (orientation data, Eq. 4.15)
    """

    def __init__(self, split: str, resolution: int, rotations: int | None = None,
                 orientation: bool = False, seed: int = 0, *, root=None,
                 classes: Sequence[str] | None = None, names: Sequence[str] | None = None,
                 n_orientations: int = 10,
                 max_angle: float = 15.0, cache: OctreeCache | str | os.PathLike | None = None,
                 in_memory: bool = False, progress: bool = True):
        self.split = _check_split(split)
        self.resolution = _check_res(resolution)
        if orientation and rotations not in (None, 1):
            raise ValueError(f"rotations: must be None with orientation=True, got {rotations!r}")
        self.orientation = bool(orientation)
        if classes is None and orientation:
            classes = ORIENTATION_CLASSES
        self.shapes = shapes(split, root=root, classes=classes, names=names)
        self.classes = CLASSES if root is None else _folder_classes(Path(root))
        self.cache = cache if isinstance(cache, OctreeCache) else OctreeCache(cache)
        items = _items(self.shapes, split, rotations, self.orientation, seed, n_orientations, max_angle)
        self.items = items
        self._memory: dict[int, fast.GridOctree] | None = {} if in_memory else None
        self.built = build_cache([(it.shape, it.rotation) for it in items], [self.resolution],
                                 self.cache, progress=progress)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int):
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} items")
        i = i % len(self)
        if self._memory is not None and i in self._memory:
            o = self._memory[i]
        else:
            it = self.items[i]
            o = self.cache.get(it.shape.sha256, self.resolution, it.rotation,
                               lambda: octree(load_shape(it.shape), self.resolution, it.rotation))
            if self._memory is not None:
                self._memory[i] = o
        target = self.items[i].target
        return o, (torch.from_numpy(target) if self.orientation else int(target))

    def targets(self) -> np.ndarray:
        """Labels (int64, (n,)) or quaternions (float32, (n, 4)) of all items."""
        if self.orientation:
            return np.stack([it.target for it in self.items])
        return np.asarray([it.target for it in self.items], dtype=np.int64)


# ----------------------------------------------------------------------------- command line
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m thesislib.octree.modelnet build ...``: pre-build the octree cache.

    .. math:: \\{\\texttt{octree}(\\mathcal{M}_s, R, \\text{rot}) : s \\in \\text{splits},
              R \\in \\text{res}, \\text{rot} \\in \\text{rotations}\\}

    Parameters
    ----------
    argv : sequence of str, optional
        ``build --res 8 16 32 64 --split train test [--rotations N] [--orientation]
        [--cache DIR] [--root DIR] [--log FILE] [--no-shipped]``, or ``pack [--out FILE]
        [--cache DIR]`` (:func:`write_pack`).

    Returns
    -------
    int
        Exit status.

    Thesis: §4.4.1 (pre-computed grid-octrees, as OctNet's ``create_data.py``)
    """
    p = argparse.ArgumentParser(prog="python -m thesislib.octree.modelnet")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="pre-build the grid-octree cache (resumable)")
    b.add_argument("--res", type=int, nargs="+", default=[8, 16, 32, 64])
    b.add_argument("--split", nargs="+", default=list(SPLITS), choices=SPLITS)
    b.add_argument("--rotations", type=int, default=None,
                   help="uniform rotations about z per shape (default: canonical pose only)")
    b.add_argument("--orientation", action="store_true",
                   help="also the orientation set (chair, 10 random rotations within ±15°)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--cache", default=None)
    b.add_argument("--root", default=None, help="a ModelNet folder tree instead of the subset")
    b.add_argument("--classes", nargs="+", default=None, help="only these classes")
    b.add_argument("--names", nargs="+", default=None, help="only these shapes (file stems)")
    b.add_argument("--log", default=None, help="append one timing line per shape to this file")
    b.add_argument("--no-shipped", action="store_true",
                   help="build what the shipped pack holds as well (the cache folder alone counts)")
    k = sub.add_parser("pack", help=f"write the shipped occupancy pack ({PACK}) of PACK_SETS")
    k.add_argument("--out", default=str(_data.data_dir() / PACK))
    k.add_argument("--cache", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.cmd == "pack":
        t0 = time.perf_counter()
        counts = write_pack(args.out, cache=args.cache)
        print(f"packed {counts} octrees into {args.out} in {time.perf_counter() - t0:.1f}s; "
              f"sha256 {_data.sha256_file(args.out)}, {os.path.getsize(args.out)} bytes")
        return 0
    cache = OctreeCache(args.cache, shipped=not args.no_shipped)
    logf = open(args.log, "a") if args.log else None
    log = (lambda line: (logf.write(line + "\n"), logf.flush())) if logf else None
    t0 = time.perf_counter()
    total = 0
    for split in args.split:
        rows = [s for s in shapes(split, root=args.root, classes=args.classes)
                if args.names is None or s.name in args.names]
        sets = [_items(rows, split, args.rotations, False, args.seed)]
        if args.orientation:
            chairs = shapes(split, root=args.root, classes=ORIENTATION_CLASSES)
            sets.append(_items(chairs, split, None, True, args.seed))
        for items in sets:
            total += build_cache([(it.shape, it.rotation) for it in items], args.res, cache, log=log)
    print(f"built {total} octrees in {time.perf_counter() - t0:.1f}s into {cache.root}")
    if logf:
        logf.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
