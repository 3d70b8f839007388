// Python bindings of the OctNet extension (thesislib.octree.fast loads this module).
#include <torch/extension.h>

#include "octree.h"

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.doc() = "OctNet grid-octree operations (ATen, at::parallel_for); see thesislib.octree.fast";
  m.def("validate", &octree::validate, "check trees/prefix_leafs; returns n_leaves");
  m.def("leaf_counts", &octree::leaf_counts, "leaves per tree (int64)");
  m.def("leaf_sizes", &octree::leaf_sizes, "cell side length of every leaf (int32)");
  m.def("to_dense", &octree::to_dense, "oc2ten, Eq. (4.6)");
  m.def("ten2oc", &octree::ten2oc, "ten2oc, Eq. (4.7); mode 0 avg, 1 max, 2 sum");
  m.def("ten2oc_backward", &octree::ten2oc_backward, "gradient of ten2oc w.r.t. the dense input");
  m.def("from_dense", &octree::from_dense, "build a grid-octree from a dense tensor");
  m.def("grid_pool", &octree::grid_pool, "grid pooling, Eq. (4.11)-(4.12); mode 0 avg, 1 max");
  m.def("grid_pool_backward", &octree::grid_pool_backward, "gradient of grid_pool");
  m.def("unpool_structure", &octree::unpool_structure, "structure of grid_unpool's output, Eq. (4.14)");
  m.def("grid_unpool", &octree::grid_unpool, "grid unpooling onto a given output structure, Eq. (4.14)");
  m.def("grid_unpool_backward", &octree::grid_unpool_backward, "gradient of grid_unpool");
  m.def("refine_data", &octree::refine_data, "copy leaf data onto a refined structure (split)");
  m.def("voxel_rows", &octree::voxel_rows, "data row of the leaf containing each voxel (n, d, h, w)");
  m.def("from_occupancy", &octree::from_occupancy, "finest-level grid-octree (trees, prefix, float data) of a bool grid");
  m.def("batch_norm_forward", &octree::batch_norm_forward,
        "volume-weighted batch normalisation over leaves (training): y, mean, biased var, invstd");
  m.def("batch_norm_backward", &octree::batch_norm_backward, "gradients of batch_norm_forward: x (None unless need_x), weight, bias");
  m.def("set_wide_kernels", &octree::set_wide_kernels, "enable/disable the AVX-512 contractions (returns the old setting)");
  m.def("conv_kernel", &octree::conv_kernel, "name of the contraction conv3x3x3 uses for (C_in, C_out, dtype)");
  m.def("voxel_table", &octree::voxel_table,
        "[slot, rows]: per tree its index into rows / 512 (-1: unsplit), per split tree the data row of each of its 512 voxels");
  const auto no_table = [] { return pybind11::arg("table") = std::vector<at::Tensor>{}; };
  m.def("oc2col", &octree::oc2col, "column matrix [n_leaves, 27 C] of Eq. (4.10)", pybind11::arg("trees"),
        pybind11::arg("prefix"), pybind11::arg("data"), pybind11::arg("grid"), no_table());
  m.def("conv3x3x3", &octree::conv3x3x3, "octree convolution, Eq. (4.10)", pybind11::arg("trees"), pybind11::arg("prefix"),
        pybind11::arg("data"), pybind11::arg("grid"), pybind11::arg("weight"), pybind11::arg("bias"), no_table());
  m.def("conv3x3x3_gemm", &octree::conv3x3x3_gemm, "octree convolution as oc2col + GEMM (the oracle of the fused kernel)",
        pybind11::arg("trees"), pybind11::arg("prefix"), pybind11::arg("data"), pybind11::arg("grid"), pybind11::arg("weight"),
        pybind11::arg("bias"), no_table());
  m.def("conv3x3x3_backward", &octree::conv3x3x3_backward, "gradients of conv3x3x3 (data, weight, bias); None where not needed",
        pybind11::arg("trees"), pybind11::arg("prefix"), pybind11::arg("data"), pybind11::arg("grid"), pybind11::arg("weight"),
        pybind11::arg("grad_out"), pybind11::arg("need_data") = true, pybind11::arg("need_weight") = true, no_table());
}
