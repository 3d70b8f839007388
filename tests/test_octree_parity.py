"""The fast path and the numpy reference share one API (Thesis §4.3.1).

* Every public name of :mod:`thesislib.octree.fast` exists in
  :mod:`thesislib.octree.reference` with the same signature, the same ``.. math::`` blocks
  and the same ``Thesis:`` line, and vice versa -- except the names listed below, each with
  the reason it belongs to one side only.  Adding a public name to one side makes this test
  fail until the other side has it too (or it is listed here with a reason).
* ``fast.GridOctree`` behaves like the reference container (same members, ``==`` is
  identity and never raises on tensors).
* Errors for tensors on the wrong device are ``TypeError`` from Python for every op, never a
  different type from the C++ extension.
"""
from __future__ import annotations

import inspect
import re
import sys

import numpy as np
import pytest
import torch

from thesislib.octree import fast
from thesislib.octree import reference as ref
from thesislib.octree.random import random_grid_octree

FAST_ONLY = {
    "extension": "the compiled C++ module itself; the reference is pure numpy",
    "to_reference": "bridge from the torch container to the numpy one (zero-copy)",
    "from_reference": "bridge from the numpy container to the torch one (zero-copy)",
    "oc2col": "the column matrix of the fast path's GEMM formulation of Eq. (4.10); the "
              "reference computes the same columns per cell inside conv3x3x3",
    **{name: "the leaf-volume-weighted batch normalisation of nn.OctBatchNorm as one extension "
             "call (speed); the reference has no normalisation layers, nn.OctBatchNorm is tested "
             "against the composed torch ops and F.batch_norm on oc2ten(O)"
       for name in ("batch_norm", "batch_norm_backward")},
}
REFERENCE_ONLY = {
    # per-tree index arithmetic of §4.3.1.1 on one bit string: the fast path does it inside
    # the C++ kernels (octree.h), it has no tensor-level counterpart
    **{name: "bit-string index arithmetic of one tree (§4.3.1.1), inside the C++ kernels"
       for name in ("bit_idx_of_voxel", "bit_string_length", "cell_origin", "cell_size",
                    "child_idx", "count_set_bits", "data_idx", "depth_of", "is_leaf",
                    "iter_leaves", "n_leaves_of_tree", "parent_idx", "set_bit", "tree_bit",
                    "tree_from_bitstring", "tree_to_bitstring", "tree_volume")},
    # numpy tables of the reference's vectorised implementation
    **{name: "numpy leaf/bit tables of the reference implementation; the fast container "
             "shares the memory layout, so to_reference(o) gives them for a fast octree"
       for name in ("LeafCells", "leaf_cells", "leaf_index_map", "leaf_mask", "leaves_per_tree",
                    "tree_bits", "trees_from_bits", "trees_from_split_cells")},
    # teaching variants of the convolution, checked against conv3x3x3
    **{name: "teaching variant of Eq. (4.9)-(4.10) and the multiplication count of Fig. 4.8"
       for name in ("MultiplicationCounter", "conv3x3x3_cell", "conv3x3x3_cell_literal",
                    "conv3x3x3_literal", "conv3x3x3_mult_count")},
    "surface_band": "dense numpy distance band (scipy's EDT); fast.split_surface calls it",
    "surface_mask": "dense numpy surface mask (scipy); fast.split_surface uses surface_band",
}


def _public(mod) -> dict:
    names = getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]
    out = {}
    for n in names:
        obj = getattr(mod, n)
        if (inspect.isfunction(obj) or inspect.isclass(obj)) and obj.__module__.startswith(mod.__name__):
            out[n] = obj
    return out


FAST, REF = _public(fast), _public(ref)
SHARED = sorted(set(FAST) & set(REF))


def math_blocks(doc: str | None) -> list[str]:
    """The ``.. math::`` blocks of a docstring, whitespace-normalised, in order."""
    lines = inspect.cleandoc(doc or "").splitlines()
    out, i = [], 0
    while i < len(lines):
        m = re.match(r"^(\s*)\.\. math::(.*)$", lines[i])
        i += 1
        if not m:
            continue
        indent, body = len(m.group(1)), [m.group(2)]
        while i < len(lines) and (not lines[i].strip()
                                  or len(lines[i]) - len(lines[i].lstrip()) > indent):
            body.append(lines[i])
            i += 1
        out.append(" ".join(" ".join(body).split()))
    return out


def thesis_line(doc: str | None) -> str | None:
    """The ``Thesis:`` paragraph of a docstring, whitespace-normalised."""
    m = re.search(r"^\s*Thesis:.*?(?=\n\s*\n|\Z)", inspect.cleandoc(doc or ""), re.M | re.S)
    return " ".join(m.group(0).split()) if m else None


def _members(cls) -> dict:
    return {n: v for n, v in vars(cls).items() if not n.startswith("_")
            and (callable(v) or isinstance(v, property))}


def test_allow_lists_are_exact():
    assert set(FAST) - set(REF) == set(FAST_ONLY)
    assert set(REF) - set(FAST) == set(REFERENCE_ONLY)
    assert len(SHARED) >= 25


@pytest.mark.parametrize("name", SHARED)
def test_same_signature(name):
    f, r = FAST[name], REF[name]
    if inspect.isclass(f):
        f, r = f.__init__, r.__init__
    pf = [(p.name, p.kind, p.default) for p in inspect.signature(f).parameters.values()]
    pr = [(p.name, p.kind, p.default) for p in inspect.signature(r).parameters.values()]
    assert pf == pr, f"{name}: fast{inspect.signature(f)} vs reference{inspect.signature(r)}"


@pytest.mark.parametrize("name", SHARED)
def test_same_maths_and_thesis_line(name):
    f, r = FAST[name], REF[name]
    assert math_blocks(f.__doc__), f"{name}: no .. math:: block"
    assert math_blocks(f.__doc__) == math_blocks(r.__doc__), name
    assert thesis_line(f.__doc__) == thesis_line(r.__doc__), name
    assert thesis_line(f.__doc__) is not None, name


def test_grid_octree_members_and_their_maths():
    fm, rm = _members(fast.GridOctree), _members(ref.GridOctree)
    assert set(fm) == set(rm)
    for n in fm:
        if isinstance(fm[n], property):
            continue
        assert math_blocks(fm[n].__doc__) == math_blocks(rm[n].__doc__), n
        assert [p.name for p in inspect.signature(fm[n]).parameters.values()] == \
            [p.name for p in inspect.signature(rm[n]).parameters.values()], n


def test_math_block_parser():
    doc = """Summary.

    .. math:: a = b
              + c

    Text.

    .. math::

        x = 1

    Thesis: §1, Eq. (2)
        continued
    """
    assert math_blocks(doc) == ["a = b + c", "x = 1"]
    assert thesis_line(doc) == "Thesis: §1, Eq. (2) continued"


# ----------------------------------------------------------------------------- the container
def _pair(seed=0, grid=(2, 1, 2, 3), c=3, p=0.6):
    r = random_grid_octree(np.random.default_rng(seed), grid, c, p, np.float32)
    return fast.from_reference(r), r


def test_equality_is_identity_on_both_sides_and_never_raises():
    f, r = _pair()
    g = fast.from_reference(ref.make_octree(r.trees.copy(), r.data.copy(), r.grid))
    for a, b in ((f, g), (r, ref.make_octree(r.trees.copy(), r.data.copy(), r.grid))):
        assert a == a and not (a == b) and a != b
        assert a in [b, a] and len({a, b, a}) == 2          # hashable, like the reference
    # contents are compared explicitly
    assert fast.same_structure(f, g) and torch.equal(f.data, g.data)
    assert ref.same_structure(r, fast.to_reference(g))


def test_members_agree():
    f, r = _pair(1)
    for n in ("n_blocks", "n_leaves", "channels", "dense_shape"):
        assert getattr(f, n) == getattr(r, n), n
    assert f.nbytes() == r.nbytes() == 16 * r.n_blocks + 4 * r.n_blocks + 4 * r.n_leaves * 3
    assert np.array_equal(fast.leaf_sizes(f).numpy(), ref.leaf_sizes(r))
    assert ref.leaf_sizes(r).dtype == np.int32 == fast.leaf_sizes(f).numpy().dtype
    assert ((ref.leaf_sizes(r).astype(np.int64) ** 3).sum() == 512 * r.n_blocks)
    h = r.with_data(np.ones((r.n_leaves, 1), np.float32))
    assert ref.same_structure(r, h) and not ref.same_structure(r, _pair(2)[1])


# ----------------------------------------------------------------------------- new fast ops
@pytest.mark.parametrize("shape", [(1, 8, 8, 8), (2, 16, 8, 24), (1, 8, 16, 8)])
@pytest.mark.parametrize("p", [0.0, 0.003, 0.05, 0.5, 1.0])
def test_structure_from_finest_mask_matches_the_reference(shape, p):
    mask = np.random.default_rng(int(1000 * p) + shape[0]).random(shape) < p
    f = fast.structure_from_finest_mask(torch.from_numpy(mask), 2)
    r = ref.structure_from_finest_mask(mask, 2)
    assert np.array_equal(f.trees.numpy(), r.trees)
    assert np.array_equal(f.prefix_leafs.numpy(), r.prefix_leafs)
    assert f.data.shape == r.data.shape and f.data.dtype == torch.float32 and not f.data.any()
    f.validate()
    # every marked voxel is a leaf of side 1
    sizes = fast.to_dense(f.with_data(fast.leaf_sizes(f).to(torch.float32)[:, None]))[:, 0]
    assert bool((sizes[torch.from_numpy(mask)] == 1).all())


def test_from_occupancy_builds_its_structure_directly(monkeypatch):
    """No detour through from_dense with marker values (the old parity trick)."""
    occ = np.random.default_rng(4).random((2, 8, 16, 8)) < 0.05
    home = sys.modules[fast.from_occupancy.__module__]      # where from_occupancy looks it up
    for mod in {fast, home}:
        if hasattr(mod, "from_dense"):
            monkeypatch.setattr(mod, "from_dense", lambda *a, **k: pytest.fail("from_dense called"))
    f, r = fast.from_occupancy(torch.from_numpy(occ)), ref.from_occupancy(occ)
    assert np.array_equal(f.trees.numpy(), r.trees) and np.array_equal(f.data.numpy(), r.data)
    g = fast.split_by_mask(fast.from_reference(random_grid_octree(np.random.default_rng(5),
                                                                  (2, 1, 2, 1), 1, 0.3)),
                           torch.from_numpy(occ))
    assert g.n_leaves > 0


def test_concat_backward_matches_the_reference():
    f, r = _pair(6, c=2)
    f2 = f.with_data(torch.randn(f.n_leaves, 3))
    g = torch.randn(f.n_leaves, 5)
    gf = fast.concat_backward(f, f2, g)
    gr = ref.concat_backward(r, fast.to_reference(f2), g.numpy())
    for a, b in zip(gf, gr):
        assert np.array_equal(a.numpy(), b)
    with pytest.raises(ValueError, match="grad_out: needs shape"):
        fast.concat_backward(f, f2, g[:, :4])


def test_from_mesh_matches_the_reference():
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.icosphere(subdivisions=1)
    f, r = fast.from_mesh(mesh, 16), ref.from_mesh(mesh, 16)
    assert np.array_equal(f.trees.numpy(), r.trees) and np.array_equal(f.data.numpy(), r.data)
    with pytest.raises(ValueError, match="resolution"):
        fast.from_mesh(mesh, 12)


# ----------------------------------------------------------------------------- wrong device
def _meta_cases():
    f, _ = _pair(7, grid=(1, 2, 2, 2), c=2)
    meta_o = fast.GridOctree(f.trees, torch.empty(f.n_leaves, 2, device="meta"), f.prefix_leafs, f.grid)
    meta_trees = fast.GridOctree(f.trees.to("meta"), f.data, f.prefix_leafs, f.grid)
    w = torch.zeros(3, 2, 3, 3, 3)
    dense = torch.zeros(1, 2, 16, 16, 16)
    meta = lambda *s: torch.empty(*s, device="meta")  # noqa: E731
    return [
        ("to_dense", lambda: fast.to_dense(meta_o)),
        ("to_dense trees", lambda: fast.to_dense(meta_trees)),
        ("to_dense_backward", lambda: fast.to_dense_backward(f, meta(1, 2, 16, 16, 16))),
        ("ten2oc x", lambda: fast.ten2oc(meta(1, 2, 16, 16, 16), f)),
        ("ten2oc structure", lambda: fast.ten2oc(dense, meta_trees)),
        ("ten2oc_backward", lambda: fast.ten2oc_backward(dense, f, meta(f.n_leaves, 2))),
        ("from_dense", lambda: fast.from_dense(meta(1, 1, 8, 8, 8))),
        ("conv weight", lambda: fast.conv3x3x3(f, meta(3, 2, 3, 3, 3))),
        ("conv bias", lambda: fast.conv3x3x3(f, w, meta(3))),
        ("conv data", lambda: fast.conv3x3x3(meta_o, w)),
        ("conv_backward", lambda: fast.conv3x3x3_backward(f, w, meta(f.n_leaves, 3))),
        ("oc2col", lambda: fast.oc2col(meta_o)),
        ("leaf_sizes", lambda: fast.leaf_sizes(meta_trees)),
        ("grid_pool", lambda: fast.grid_pool(meta_o)),
        ("grid_pool_backward", lambda: fast.grid_pool_backward(f, meta(8, 2))),
        ("grid_unpool", lambda: fast.grid_unpool(meta_o)),
        ("grid_unpool guide", lambda: fast.grid_unpool(fast.grid_pool(f),
                                                       fast.GridOctree(f.trees, meta(f.n_leaves, 2),
                                                                       f.prefix_leafs, f.grid))),
        ("grid_unpool_backward", lambda: fast.grid_unpool_backward(fast.grid_pool(f), meta(8, 2))),
        ("apply_pointwise", lambda: fast.apply_pointwise(meta_o, torch.relu)),
        ("concat", lambda: fast.concat(f, meta_o)),
        ("concat_backward", lambda: fast.concat_backward(f, f, meta(f.n_leaves, 4))),
        ("split_by_mask", lambda: fast.split_by_mask(f, meta(1, 16, 16, 16).bool())),
        ("split_surface", lambda: fast.split_surface(meta_o, 1.0)),
        ("structure_from_finest_mask", lambda: fast.structure_from_finest_mask(meta(1, 8, 8, 8).bool())),
        ("from_occupancy", lambda: fast.from_occupancy(meta(1, 8, 8, 8).bool())),
        ("from_points", lambda: fast.from_points(meta(3, 3), torch.zeros(3, 1), (1, 1, 1))),
        ("to_reference", lambda: fast.to_reference(meta_o)),
        ("validate", lambda: meta_o.validate()),
    ]


@pytest.mark.parametrize("name, call", _meta_cases(), ids=[c[0] for c in _meta_cases()])
def test_wrong_device_is_a_type_error_from_python(name, call):
    with pytest.raises(TypeError, match="CPU|device"):
        call()


def test_the_extension_itself_would_answer_differently():
    """Why the Python checks matter: the C++ check raises ValueError for the same input."""
    f, _ = _pair(8, grid=(1, 1, 1, 1), c=1)
    with pytest.raises(ValueError, match="CPU"):
        fast.extension().to_dense(f.trees, f.prefix_leafs, torch.empty(f.n_leaves, 1, device="meta"),
                                  list(f.grid))
