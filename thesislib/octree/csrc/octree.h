// Shallow-octree bit arithmetic and shared helpers of the OctNet extension.
//
// Memory layout (identical to thesislib.octree.reference and griegler/octnet):
//   trees        int32 [n_blocks, 4]  73-bit string per shallow octree; bit i is bit i%32 of word i/32
//   prefix_leafs int32 [n_blocks]     exclusive prefix sum of leaves per tree
//   data         float/double [n_leaves, C]  leaves in data-index order (Eq. 4.3)
// Bit 0 = root (size 8), bits 1..8 depth 1 (size 4), bits 9..72 depth 2 (size 2); the depth-3
// voxels (size 1) have virtual bit indices 73..584 and are leaves whenever their parent is set.
// Child order inside a parent: d*4 + h*2 + w.  Thesis: Sec. 4.3.1.1, Eq. (4.1)-(4.3).
#pragma once

#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <cstdint>

namespace octree {

inline bool isset(const int32_t* t, int i) {
  return ((static_cast<uint32_t>(t[i >> 5]) >> (i & 31)) & 1u) != 0;
}

inline void setbit(int32_t* t, int i) {
  t[i >> 5] = static_cast<int32_t>(static_cast<uint32_t>(t[i >> 5]) | (1u << (i & 31)));
}

// number of set bits in [from, to), 0 <= from <= to <= 96
inline int cnt1(const int32_t* t, int from, int to) {
  int c = 0;
  for (int w = 0; w < 3; ++w) {
    const int lo = std::max(from - 32 * w, 0);
    const int hi = std::min(to - 32 * w, 32);
    if (hi > lo) {
      const int r = hi - lo;
      const uint32_t m = (r == 32) ? 0xFFFFFFFFu : (((1u << r) - 1u) << lo);
      c += __builtin_popcount(static_cast<uint32_t>(t[w]) & m);
    }
  }
  return c;
}

inline int cnt0(const int32_t* t, int from, int to) { return (to - from) - cnt1(t, from, to); }

inline int parent_bit(int b) { return (b - 1) / 8; }
inline int child_bit(int b, int k) { return 8 * b + 1 + k; }
inline int n_leaves_of_tree(const int32_t* t) { return 1 + 7 * cnt1(t, 0, 73); }
inline int size_of_bit(int b) { return b == 0 ? 8 : (b < 9 ? 4 : (b < 73 ? 2 : 1)); }

// Eq. (4.3): data index of the leaf with bit index b (b may be a depth-3 virtual bit).
inline int data_idx(const int32_t* t, int b) {
  if (b == 0) return 0;
  int idx = cnt0(t, 0, std::min(b, 73));
  const int p = parent_bit(b);
  if (p > 1) idx -= 8 * cnt0(t, 1, p);
  if (b > 72) idx += b - 73;
  return idx;
}

// true iff no bit beyond 72 is set and every set bit has its parent set (word operations only)
inline bool tree_bits_ok(const int32_t* t) {
  const uint32_t w0 = static_cast<uint32_t>(t[0]), w1 = static_cast<uint32_t>(t[1]), w2 = static_cast<uint32_t>(t[2]);
  if (t[3] != 0 || (w2 >> 9) != 0) return false;
  if (!(w0 & 1u)) return ((w0 >> 1) | w1 | w2) == 0;  // unsplit root: nothing else may be set
  const uint64_t lo = static_cast<uint64_t>(w0) | (static_cast<uint64_t>(w1) << 32);
  for (int p = 1; p <= 8; ++p) {  // children of depth-1 bit p are bits 8p+1 .. 8p+8
    if ((w0 >> p) & 1u) continue;
    const int s = 8 * p + 1;
    uint64_t g;
    if (s + 8 <= 64) g = lo >> s;
    else if (s >= 64) g = static_cast<uint64_t>(w2) >> (s - 64);
    else g = (lo >> s) | (static_cast<uint64_t>(w2) << (64 - s));
    if (g & 0xFFu) return false;
  }
  return true;
}

// bit index of the deepest cell containing local voxel (d, h, w), 0 <= d, h, w < 8
inline int voxel_bit(const int32_t* t, int d, int h, int w) {
  if (!isset(t, 0)) return 0;
  const int b1 = 1 + ((d >> 2) << 2) + ((h >> 2) << 1) + (w >> 2);
  if (!isset(t, b1)) return b1;
  const int b2 = child_bit(b1, (((d >> 1) & 1) << 2) + (((h >> 1) & 1) << 1) + ((w >> 1) & 1));
  if (!isset(t, b2)) return b2;
  return child_bit(b2, ((d & 1) << 2) + ((h & 1) << 1) + (w & 1));
}

inline void child_offset(int k, int half, int& d, int& h, int& w) {
  d += half * ((k >> 2) & 1);
  h += half * ((k >> 1) & 1);
  w += half * (k & 1);
}

// local origin of a cell given its bit index
inline void bit_origin(int b, int& d, int& h, int& w) {
  d = h = w = 0;
  if (b == 0) return;
  int chain[3];
  int n = 0;
  while (b > 0) { chain[n++] = b; b = parent_bit(b); }
  int half = 4;
  for (int i = n - 1; i >= 0; --i) {
    child_offset((chain[i] - 1) % 8, half, d, h, w);
    half >>= 1;
  }
}

// Calls f(bit, data_idx, d, h, w, size) for every leaf of tree t, in data-index order.
template <typename F>
inline void for_each_leaf(const int32_t* t, F&& f) {
  if (!isset(t, 0)) { f(0, 0, 0, 0, 0, 8); return; }
  int idx = 0;
  for (int b = 1; b < 9; ++b) {
    if (!isset(t, b)) { int d, h, w; bit_origin(b, d, h, w); f(b, idx++, d, h, w, 4); }
  }
  for (int b = 9; b < 73; ++b) {
    if (isset(t, parent_bit(b)) && !isset(t, b)) { int d, h, w; bit_origin(b, d, h, w); f(b, idx++, d, h, w, 2); }
  }
  for (int p = 9; p < 73; ++p) {
    if (!isset(t, p)) continue;
    int pd, ph, pw;
    bit_origin(p, pd, ph, pw);
    for (int k = 0; k < 8; ++k) {
      int d = pd, h = ph, w = pw;
      child_offset(k, 1, d, h, w);
      f(child_bit(p, k), idx++, d, h, w, 1);
    }
  }
}

// Grid description shared by all kernels.
struct Grid {
  int64_t n, d, h, w;
  int64_t blocks() const { return n * d * h * w; }
  int64_t idx(int64_t gn, int64_t gd, int64_t gh, int64_t gw) const { return ((gn * d + gd) * h + gh) * w + gw; }
  void split(int64_t i, int64_t& gn, int64_t& gd, int64_t& gh, int64_t& gw) const {
    gw = i % w; i /= w; gh = i % h; i /= h; gd = i % d; gn = i / d;
  }
};

// Input checks (TORCH_CHECK) shared by every entry point; returns the grid.
Grid check_structure(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid, const char* who);
void check_data(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, const char* who);
void check_float(const at::Tensor& x, const char* name, const char* who);
at::Tensor prefix_from_counts(const at::Tensor& counts);

// structure.cpp
at::Tensor validate(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid);
at::Tensor leaf_counts(const at::Tensor& trees);
at::Tensor leaf_sizes(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid);
at::Tensor to_dense(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid);
at::Tensor ten2oc(const at::Tensor& x, const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid, int64_t mode);
at::Tensor ten2oc_backward(const at::Tensor& x, const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                           const at::Tensor& grad_data, int64_t mode);
std::vector<at::Tensor> from_dense(const at::Tensor& x, double atol);
std::vector<at::Tensor> grid_pool(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                                  std::vector<int64_t> grid, int64_t mode);
at::Tensor grid_pool_backward(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                              std::vector<int64_t> grid, const at::Tensor& out_trees, const at::Tensor& out_prefix,
                              const at::Tensor& grad_out, int64_t mode);
std::vector<at::Tensor> unpool_structure(const at::Tensor& trees, std::vector<int64_t> grid);
at::Tensor grid_unpool(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                       const at::Tensor& out_trees, const at::Tensor& out_prefix);
at::Tensor grid_unpool_backward(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                                const at::Tensor& out_trees, const at::Tensor& out_prefix, const at::Tensor& grad_out);

at::Tensor refine_data(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                       std::vector<int64_t> grid, const at::Tensor& new_trees, const at::Tensor& new_prefix);
at::Tensor voxel_rows(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                      const at::Tensor& coords);

std::vector<at::Tensor> from_occupancy(const at::Tensor& occ);
std::vector<at::Tensor> batch_norm_forward(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                                           const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias,
                                           double eps);
std::vector<at::Tensor> batch_norm_backward(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                                            const at::Tensor& x, const at::Tensor& grad_y, const at::Tensor& mean,
                                            const at::Tensor& invstd, const at::Tensor& weight, bool need_x);

// conv.cpp (table: {} or voxel_table(trees, prefix, grid), the voxel -> leaf-row table of the split trees)
bool set_wide_kernels(bool on);
std::string conv_kernel(int64_t C, int64_t Co, const std::string& dtype);
std::vector<at::Tensor> voxel_table(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid);
at::Tensor oc2col(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                  const std::vector<at::Tensor>& table = {});
at::Tensor conv3x3x3(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                     const at::Tensor& weight, const at::Tensor& bias, const std::vector<at::Tensor>& table = {});
at::Tensor conv3x3x3_gemm(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                          const at::Tensor& weight, const at::Tensor& bias, const std::vector<at::Tensor>& table = {});
std::vector<at::Tensor> conv3x3x3_backward(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                                           std::vector<int64_t> grid, const at::Tensor& weight, const at::Tensor& grad_out,
                                           bool need_data = true, bool need_weight = true,
                                           const std::vector<at::Tensor>& table = {});

}  // namespace octree
