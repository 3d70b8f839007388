"""OctNet's grid-octree on torch tensors, backed by the compiled C++ extension (Thesis §4.3.1).

Same function names and semantics as :mod:`thesislib.octree.reference`, on the same memory
layout (so conversion is zero-copy and ``.oc`` files are shared):

* ``trees`` int32 ``[n_blocks, 4]`` -- one 73-bit string per shallow octree,
* ``data`` float32/float64 ``[n_leaves, C]`` -- leaves in data-index order (Eq. 4.3),
* ``prefix_leafs`` int32 ``[n_blocks]`` -- exclusive prefix sum of leaves per tree,
* ``grid`` = (N, D, H, W) in trees.

Every operation runs in the extension built by :mod:`thesislib.octree.build`; importing this
module builds it if needed and raises ``ImportError`` naming the compiler log if that fails
(there is no numpy fallback). Autograd wrappers live in :mod:`thesislib.octree.nn`.

The modules mirror :mod:`thesislib.octree.reference` file by file (``container``,
``convert``, ``build``, ``conv``, ``pool``, ``pointwise``, ``io``, ``structure``); import
the operations from here (``from thesislib.octree import fast; fast.conv3x3x3``).

Thesis: §4.3.1.1-§4.3.1.2, Eq. (4.1)-(4.14)
"""
from thesislib.octree.fast._extension import _ext, extension
from thesislib.octree.fast.build import (from_dense, from_mesh, from_occupancy, from_points,
                                         structure_from_finest_mask)
from thesislib.octree.fast.container import (GridOctree, _check_cpu, _check_data_tensor,
                                             _check_octree, _dense_input, _make, _prefix_leafs,
                                             _require_same_structure, from_reference, leaf_sizes,
                                             make_octree, same_structure, to_reference)
from thesislib.octree.fast.conv import conv3x3x3, conv3x3x3_backward, oc2col
from thesislib.octree.fast.convert import (MODES, _mode, ten2oc, ten2oc_backward, to_dense,
                                           to_dense_backward)
from thesislib.octree.fast.io import read_oc, write_oc
from thesislib.octree.fast.pointwise import (apply_pointwise, batch_norm, batch_norm_backward, concat,
                                             concat_backward)
from thesislib.octree.fast.pool import (POOL_MODES, grid_pool, grid_pool_backward, grid_unpool,
                                        grid_unpool_backward)
from thesislib.octree.fast.structure import split_by_mask, split_surface

__all__ = [
    "extension", "MODES", "POOL_MODES",
    "GridOctree", "make_octree", "to_reference", "from_reference", "same_structure", "leaf_sizes",
    "from_dense", "from_mesh", "from_occupancy", "from_points", "structure_from_finest_mask",
    "to_dense", "to_dense_backward", "ten2oc", "ten2oc_backward",
    "conv3x3x3", "conv3x3x3_backward", "oc2col",
    "grid_pool", "grid_pool_backward", "grid_unpool", "grid_unpool_backward",
    "apply_pointwise", "concat", "concat_backward", "batch_norm", "batch_norm_backward",
    "read_oc", "write_oc",
    "split_by_mask", "split_surface",
]
