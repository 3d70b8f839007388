// Octree convolution (Eq. 4.10): fused direct kernels for the forward pass and the weight
// gradient (the input gradient is the forward kernel with the flipped, transposed weights, summing
// instead of averaging over each cell: conv_fused's sums form).
//
// out_i = b + (1/|Q_i|) sum_{p in Q_i} sum_k W_k x(p + k)
//       = b + sum_k W_k col_i[k],   col_i[k] = (1/|Q_i|) sum_{q in Q_i + k} x(q),
// i.e. the column of leaf i holds, for each of the 27 kernel offsets k, the average of the
// zero-padded dense input x = oc2ten(O) over the cell Q_i shifted by k.
//
// Every cell lies inside its shallow octree, so every shifted cell lies inside the tree's 8^3
// voxels plus a one-voxel halo: the face / edge / corner slabs of the 26 neighbouring trees
// (Fig. 4.8).  Both kernels therefore work tree by tree on a thread-local 10^3 patch of dense
// values, gathered once per tree (fill_patch): each of the tree's own leaves broadcasts its row
// over its cell, a single-leaf neighbour broadcasts its row over its slab, and a split neighbour's
// slab is gathered voxel by voxel through its voxel -> leaf-row table.
// From the patch
//   * a size-1 leaf's column is just the 27 patch values around it, and the 8 siblings of a
//     depth-2 cell are contracted with W together (contract8: 8 x C_out accumulators kept in
//     vector registers, no column ever written to memory);
//   * a cell of size s >= 2 reduces its (s+2)^3 window to its 27 shifted-cell averages by
//     separable running window sums (cell_column; an unsplit tree needs only its halo,
//     unsplit_column, and one among unsplit neighbours not even that: 27 constant blocks,
//     isolated_column); these rows are contracted 8 at a time.
// The contraction has a generic 256-bit version and two AVX-512 ones, chosen per call from the
// channel counts and the CPU (Kernel); the hot loops are compiled for x86-64, -v3 and -v4.
// The generic contractions are also compiled for C_in in {1, 8, 16, 32, 64} (contract8_fixed,
// accumulate8_fixed): every column value at a constant offset, the weights packed by vectors.
// The weight gradient walks the same patches: 8 columns at a time are multiplied by 8 rows of
// grad_out into a thread's [27][C][C_out] accumulator (accumulate8), no column written.
// oc2col writes the same columns to memory (the oracle of the fused kernels:
// conv3x3x3_gemm = oc2col + one GEMM per chunk of leaves; tests compare col^T G too).
#include "octree.h"

#include <type_traits>
#include <utility>
#include <vector>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace octree {

namespace {

// Voxel -> leaf-row lookup table for the split trees (unsplit trees are a single leaf): built
// here, or handed in by the caller (voxel_table, cached per octree by thesislib.octree.fast), so
// that the convolutions of one structure (the layers of a stage, forward and backward) build it once.
struct VoxelTable {
  std::vector<int32_t> own_slot, own_rows;   // the table built here (empty when handed in)
  const int32_t* slot = nullptr;  // per tree: index into rows / 512, or -1 if the tree is one leaf
  const int32_t* rows = nullptr;  // [n_split * 512] global leaf row of each local voxel (d*64 + h*8 + w)
};

// Fills slot[nb] and returns the number of split trees.
inline int32_t table_slots(const int32_t* trees, int64_t nb, int32_t* slot) {
  int32_t n = 0;
  for (int64_t t = 0; t < nb; ++t) slot[t] = isset(trees + 4 * t, 0) ? n++ : -1;
  return n;
}

inline void table_rows(const int32_t* trees, const int32_t* prefix, int64_t nb, const int32_t* slot, int32_t* rows) {
  at::parallel_for(0, nb, 256, [&](int64_t b0, int64_t b1) {
    for (int64_t t = b0; t < b1; ++t) {
      if (slot[t] < 0) continue;
      int32_t* r = rows + static_cast<int64_t>(slot[t]) * 512;
      const int32_t p = prefix[t];
      for_each_leaf(trees + 4 * t, [&](int, int di, int d, int h, int w, int s) {
        for (int dd = 0; dd < s; ++dd)
          for (int hh = 0; hh < s; ++hh)
            for (int ww = 0; ww < s; ++ww) r[((d + dd) * 8 + h + hh) * 8 + w + ww] = p + di;
      });
    }
  });
}

// The table of the kernels: table = {} builds it; else table = voxel_table(trees, prefix, grid),
// checked for its shapes and its slots (so that a table of another structure cannot make a kernel
// read out of bounds; its rows are the caller's promise).
inline void make_table(const int32_t* trees, const int32_t* prefix, int64_t nb, const std::vector<at::Tensor>& table,
                       VoxelTable& T) {
  if (table.empty()) {
    T.own_slot.resize(nb);
    const int32_t n = table_slots(trees, nb, T.own_slot.data());
    T.own_rows.resize(static_cast<size_t>(n) * 512);
    table_rows(trees, prefix, nb, T.own_slot.data(), T.own_rows.data());
    T.slot = T.own_slot.data();
    T.rows = T.own_rows.data();
    return;
  }
  TORCH_CHECK_VALUE(table.size() == 2, "voxel table: needs [slot, rows], got ", table.size(), " tensors");
  const at::Tensor &slot = table[0], &rows = table[1];
  for (const auto* x : {&slot, &rows})
    TORCH_CHECK_VALUE(x->device().is_cpu() && x->scalar_type() == at::kInt && x->is_contiguous() && x->dim() == 1,
                      "voxel table: slot and rows must be contiguous 1-D int32 CPU tensors");
  TORCH_CHECK_VALUE(slot.numel() == nb, "voxel table: slot has ", slot.numel(), " entries for ", nb, " trees");
  const int32_t* sp = slot.data_ptr<int32_t>();
  int32_t n = 0;
  for (int64_t t = 0; t < nb; ++t)
    TORCH_CHECK_VALUE(sp[t] == (isset(trees + 4 * t, 0) ? n++ : -1), "voxel table: slot ", t,
                      " does not match the trees (a table of another octree?)");
  TORCH_CHECK_VALUE(rows.numel() == static_cast<int64_t>(n) * 512, "voxel table: rows has ", rows.numel(),
                    " entries for ", n, " split trees");
  T.slot = sp;
  T.rows = rows.data_ptr<int32_t>();
}

// The input of a kernel: structure, data and the voxel -> leaf table of its split trees.
template <typename scalar_t>
struct View {
  const int32_t* trees;
  const int32_t* prefix;
  const scalar_t* data;
  Grid G;
  int64_t C;
  VoxelTable table;
  std::vector<scalar_t> zero;  // a zero row of C channels (the padding outside the grid)
  bool sums = false;           // columns of sums over the shifted cells instead of averages
  View() = default;
  View(const View&) = delete;  // table may point into its own vectors
};

template <typename scalar_t>
void init_view(View<scalar_t>& V, const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
               const Grid& G, const std::vector<at::Tensor>& table) {
  V.trees = trees.data_ptr<int32_t>();
  V.prefix = prefix.data_ptr<int32_t>();
  V.data = data.data_ptr<scalar_t>();
  V.G = G;
  V.C = data.size(1);
  make_table(V.trees, V.prefix, G.blocks(), table, V.table);
  V.zero.assign(std::max<int64_t>(data.size(1), 1), scalar_t(0));
}

// ------------------------------------------------------------------------------- 256-bit vectors
// GCC/Clang vector extensions: one vector of output channels (8 floats or 4 doubles); the
// default build lowers it to two SSE registers, the x86-64-v3/v4 clones to one AVX register.
template <typename T> struct Vec;
template <> struct Vec<float> { typedef float type __attribute__((vector_size(32))); };
template <> struct Vec<double> { typedef double type __attribute__((vector_size(32))); };
template <typename T> using vec_t = typename Vec<T>::type;
template <typename T> constexpr int kLanes = 32 / sizeof(T);

template <typename T> __attribute__((always_inline)) inline vec_t<T> vload(const T* p) {
  vec_t<T> v;
  __builtin_memcpy(&v, p, sizeof v);
  return v;
}
template <typename T> __attribute__((always_inline)) inline void vstore(T* p, const vec_t<T>& v) { __builtin_memcpy(p, &v, sizeof v); }

// A "lane" is what the channel loops step by: one vector of channels, or one channel (the
// remainder when C is not a multiple of the vector width).
template <typename T>
struct VecLane {
  using type = vec_t<T>;
  static constexpr int width = kLanes<T>;
  static type load(const T* p) { return vload(p); }
  static void store(T* p, const type& v) { vstore(p, v); }
};
template <typename T>
struct OneLane {
  using type = T;
  static constexpr int width = 1;
  static type load(const T* p) { return *p; }
  static void store(T* p, const type& v) { *p = v; }
};

// Runs f.template operator()<Lane>(c0) for every channel block c0 of C.
template <typename T, typename F>
inline void for_lanes(int64_t C, F&& f) {
  int64_t c = 0;
  for (; c + kLanes<T> <= C; c += kLanes<T>) f.template operator()<VecLane<T>>(c);
  for (; c < C; ++c) f.template operator()<OneLane<T>>(c);
}

template <typename T> inline void copy_c(const T* __restrict__ x, T* __restrict__ v, int64_t C) {
  int64_t c = 0;
  for (; c + kLanes<T> <= C; c += kLanes<T>) vstore(v + c, vload(x + c));
  for (; c < C; ++c) v[c] = x[c];
}
template <typename T> inline void zero_c(T* v, int64_t C) {
  int64_t c = 0;
  for (; c + kLanes<T> <= C; c += kLanes<T>) vstore(v + c, vec_t<T>{});
  for (; c < C; ++c) v[c] = T(0);
}

// ----------------------------------------------------------------------------- the tree patch
constexpr int kP = 10;  // patch side: 8 voxels + 2 halo; local voxel (d, h, w) sits at (d+1, h+1, w+1)

constexpr int pidx(int a, int b, int c) { return (a * kP + b) * kP + c; }

// Where every halo voxel comes from, grouped by neighbour: the entries [start[e], start[e + 1]) are
// the patch voxels pos[i] of the one-voxel shell that lie in the tree at neighbour offset e
// (e = (ed+1)*9 + (eh+1)*3 + (ew+1); 13, the tree itself, owns none), each with its voxel local[i]
// (d*64 + h*8 + w) in that tree, in patch order.
constexpr int kHalo = kP * kP * kP - 512;
struct HaloMap {
  int16_t start[28], pos[kHalo], local[kHalo];
};

inline const HaloMap& halo_map() {
  static const HaloMap M = [] {
    HaloMap m{};
    // along one axis: padded index a -> neighbour offset (0, 1, 2 for -1, 0, +1) and local index
    auto axis = [](int a, int& e, int& l) {
      e = a == 0 ? 0 : (a == kP - 1 ? 2 : 1);
      l = a == 0 ? 7 : (a == kP - 1 ? 0 : a - 1);
    };
    int n = 0;
    for (int e = 0; e < 27; ++e) {
      m.start[e] = static_cast<int16_t>(n);
      for (int a = 0; a < kP; ++a)
        for (int b = 0; b < kP; ++b)
          for (int c = 0; c < kP; ++c) {
            int ea, la, eb, lb, ec, lc;
            axis(a, ea, la);
            axis(b, eb, lb);
            axis(c, ec, lc);
            if ((ea * 3 + eb) * 3 + ec != e || e == 13) continue;
            m.pos[n] = static_cast<int16_t>(pidx(a, b, c));
            m.local[n] = static_cast<int16_t>((la * 8 + lb) * 8 + lc);
            ++n;
          }
    }
    m.start[27] = static_cast<int16_t>(n);
    return m;
  }();
  return M;
}

// One data row of C channels into the patch; CC = C when known at compile time (0: run time).
template <typename T, int CC>
__attribute__((always_inline)) inline void copy_row(const T* __restrict__ x, T* __restrict__ v, int64_t C) {
  if constexpr (CC == 0) {
    copy_c(x, v, C);
  } else if constexpr (CC % kLanes<T> == 0) {
#pragma GCC unroll 16
    for (int c = 0; c < CC; c += kLanes<T>) vstore(v + c, vload(x + c));
  } else {
#pragma GCC unroll 16
    for (int c = 0; c < CC; ++c) v[c] = x[c];
  }
}

// The same data row x of C channels into the n patch voxels P + off(i) * C, i < n (a single-leaf
// neighbour's slab, a cell of the tree itself): the row is read once, into registers when C is fixed.
template <typename T, int CC, typename Off>
__attribute__((always_inline)) inline void broadcast_row(const T* x, T* P, int n, int64_t C, Off&& off) {
  if constexpr (CC != 0 && CC % kLanes<T> == 0 && CC <= 8 * kLanes<T>) {
    vec_t<T> r[CC / kLanes<T>];
#pragma GCC unroll 8
    for (int c = 0; c < CC / kLanes<T>; ++c) r[c] = vload(x + c * kLanes<T>);
    for (int i = 0; i < n; ++i) {
      T* v = P + static_cast<int64_t>(off(i)) * CC;
#pragma GCC unroll 8
      for (int c = 0; c < CC / kLanes<T>; ++c) vstore(v + c * kLanes<T>, r[c]);
    }
  } else if constexpr (CC == 1) {
    const T r = x[0];
    for (int i = 0; i < n; ++i) P[off(i)] = r;
  } else {
    for (int i = 0; i < n; ++i) copy_c(x, P + static_cast<int64_t>(off(i)) * C, C);
  }
}

// The 27 trees around tree t (e = (ed+1)*9 + (eh+1)*3 + (ew+1), 13 = t itself), each as a base row
// pointer and, if it is split, its voxel -> row table (its rows in the voxel table); a single
// leaf has no table and its base is that leaf's row (or a zero row outside the grid).
template <typename T>
struct Neighbours {
  const T* base[27];
  const int32_t* rows[27];  // null unless split
  uint32_t split;           // bit e: neighbour e is split (its voxels have their own rows)
  bool any_split() const { return (split & ~(1u << 13)) != 0; }  // some neighbour other than t itself
};

template <typename T>
void find_neighbours(const View<T>& V, int64_t t, Neighbours<T>& N) {
  int64_t gn, gd, gh, gw;
  V.G.split(t, gn, gd, gh, gw);
  N.split = 0;
  for (int e = 0; e < 27; ++e) {
    const int64_t nd = gd + e / 9 - 1, nh = gh + (e / 3) % 3 - 1, nw = gw + e % 3 - 1;
    const bool inside = nd >= 0 && nh >= 0 && nw >= 0 && nd < V.G.d && nh < V.G.h && nw < V.G.w;
    const int64_t tn = inside ? V.G.idx(gn, nd, nh, nw) : -1;
    const int32_t slot = inside ? V.table.slot[tn] : -1;
    N.rows[e] = slot >= 0 ? V.table.rows + static_cast<int64_t>(slot) * 512 : nullptr;
    N.base[e] = slot >= 0 ? V.data : (inside ? V.data + static_cast<int64_t>(V.prefix[tn]) * V.C : V.zero.data());
    N.split |= static_cast<uint32_t>(slot >= 0) << e;
  }
}

// P[pidx(a, b, c) * C + ci]: the zero-padded dense input on tree t's 10^3 patch, i.e. its one-voxel
// shell of face / edge / corner slabs of the 26 neighbours and, if interior, its own 8^3 voxels
// (an unsplit tree's columns need only the shell: unsplit_column).  A single-leaf neighbour's slab
// is its one row broadcast, a split one's is gathered row by row through its voxel table; the
// interior is filled leaf by leaf, each leaf's row broadcast over its cell (no table lookups).
template <typename T, int CC>
void fill_patch_c(const View<T>& V, const Neighbours<T>& N, int64_t t, T* P, bool interior) {
  const int64_t C = CC ? CC : V.C;
  const HaloMap& M = halo_map();
  for (int e = 0; e < 27; ++e) {
    if (e == 13) continue;
    const int16_t* pos = M.pos + M.start[e];
    const int n = M.start[e + 1] - M.start[e];
    if (!((N.split >> e) & 1u)) {
      broadcast_row<T, CC>(N.base[e], P, n, C, [&](int i) { return pos[i]; });
    } else {
      const T* base = N.base[e];
      const int32_t* rows = N.rows[e];
      const int16_t* local = M.local + M.start[e];
      for (int i = 0; i < n; ++i)
        copy_row<T, CC>(base + static_cast<int64_t>(rows[local[i]]) * C, P + static_cast<int64_t>(pos[i]) * C, C);
    }
  }
  if (!interior) return;
  const T* x = V.data + static_cast<int64_t>(V.prefix[t]) * C;
  for_each_leaf(V.trees + 4 * t, [&](int, int di, int d, int h, int w, int s) {
    const T* row = x + static_cast<int64_t>(di) * C;
    if (s == 1) return copy_row<T, CC>(row, P + static_cast<int64_t>(pidx(d + 1, h + 1, w + 1)) * C, C);
    for (int a = 0; a < s; ++a)
      for (int b = 0; b < s; ++b) {
        const int q = pidx(d + 1 + a, h + 1 + b, w + 1);
        broadcast_row<T, CC>(row, P, s, C, [&](int i) { return q + i; });
      }
  });
}

template <typename T>
void fill_patch(const View<T>& V, const Neighbours<T>& N, int64_t t, T* P, bool interior) {
  switch (V.C) {
    case 1: return fill_patch_c<T, 1>(V, N, t, P, interior);
    case 8: return fill_patch_c<T, 8>(V, N, t, P, interior);
    case 16: return fill_patch_c<T, 16>(V, N, t, P, interior);
    case 32: return fill_patch_c<T, 32>(V, N, t, P, interior);
    case 64: return fill_patch_c<T, 64>(V, N, t, P, interior);
    default: return fill_patch_c<T, 0>(V, N, t, P, interior);
  }
}

// o[i] = sum_{j < s} x(i + j) for the windows i = 0, 1, 2 (running sums: each later window adds
// one slice and drops one)
template <typename L, typename X>
inline void windows3(X&& x, int s, L* o, int o_stride) {
  L acc = x(0);
  for (int j = 1; j < s; ++j) acc += x(j);
  const L a1 = acc - x(0) + x(s);
  o[0] = acc;
  o[o_stride] = a1;
  o[2 * o_stride] = a1 - x(1) + x(s + 1);
}

// Given the w-windows sw[(x*m + y)*3 + c] of an m^3 window (m = s + 2), the 27 sums
// r[(a*3 + b)*3 + c] over the s^3 boxes: windows along h, then along d.
template <typename L>
inline void windows_hd(const L* sw, int m, int s, L* r) {
  L sh[kP * 9];  // sh[(x*3 + b)*3 + c]
  for (int x = 0; x < m; ++x)
    for (int c = 0; c < 3; ++c) windows3<L>([&](int j) { return sw[(x * m + j) * 3 + c]; }, s, sh + x * 9 + c, 3);
  for (int bc = 0; bc < 9; ++bc) windows3<L>([&](int j) { return sh[j * 9 + bc]; }, s, r + bc, 9);
}

// Column row[k * C + ci] (k = kd*9 + kh*3 + kw) of the cell of size s >= 2 at local (d, h, w): the
// 27 averages over the cell shifted by (kd-1, kh-1, kw-1), from its (s+2)^3 patch window at padded
// (d, h, w), separably (w, then h, then d), one channel block at a time.
template <typename T, int s>
void cell_column_s(const T* P, int d, int h, int w, int64_t C, bool sums, T* row) {
  constexpr int m = s + 2;
  const T inv = sums ? T(1) : T(1) / static_cast<T>(s * s * s);
  for_lanes<T>(C, [&]<typename Ln>(int64_t c0) {
    using L = typename Ln::type;
    L sw[kP * kP * 3], r[27];
    for (int x = 0; x < m; ++x)  // sw[(x*m + y)*3 + c]: windows along w
      for (int y = 0; y < m; ++y) {
        const T* src = P + pidx(d + x, h + y, w) * C + c0;
        windows3<L>([&](int j) { return Ln::load(src + j * C); }, s, sw + (x * m + y) * 3, 1);
      }
    windows_hd(sw, m, s, r);
    for (int k = 0; k < 27; ++k) Ln::store(row + k * C + c0, r[k] * inv);
  });
}

// cell_column with the cell size known at compile time (s = 2 or 4: the window loops unrolled).
template <typename T>
void cell_column(const T* P, int d, int h, int w, int s, int64_t C, bool sums, T* row) {
  if (s == 2) return cell_column_s<T, 2>(P, d, h, w, C, sums, row);
  cell_column_s<T, 4>(P, d, h, w, C, sums, row);
}

// Column of an unsplit tree (one leaf of size 8, value v) from its halo alone: the interior is
// constant, so each shifted-cell sum is v times the voxels of the shifted cell inside the tree
// (7 or 8 per axis) plus the halo voxels it covers; the interior of P is never read.
template <typename T>
void unsplit_column(const T* P, const T* v, int64_t C, bool sums, T* row) {
  constexpr int m = kP, s = 8;
  const T inv = sums ? T(1) : T(1) / T(512);
  for_lanes<T>(C, [&]<typename Ln>(int64_t c0) {
    using L = typename Ln::type;
    L sw[kP * kP * 3], r[27];
    const L zero = L{} * T(0);
    for (int x = 0; x < m; ++x)
      for (int y = 0; y < m; ++y) {
        const T* src = P + pidx(x, y, 0) * C + c0;
        L* o = sw + (x * m + y) * 3;
        if (x > 0 && x < m - 1 && y > 0 && y < m - 1) {  // interior row: halo only at its two ends
          o[0] = Ln::load(src);
          o[1] = zero;
          o[2] = Ln::load(src + (m - 1) * C);
        } else {
          windows3<L>([&](int j) { return Ln::load(src + j * C); }, s, o, 1);
        }
      }
    windows_hd(sw, m, s, r);
    const L val = Ln::load(v + c0);
    for (int k = 0; k < 27; ++k) {
      const int n = (k / 9 == 1 ? 8 : 7) * ((k / 3) % 3 == 1 ? 8 : 7) * (k % 3 == 1 ? 8 : 7);
      Ln::store(row + k * C + c0, (r[k] + val * static_cast<T>(n)) * inv);
    }
  });
}

// Per axis and shift k in {0, 1, 2}: the blocks e with a non-zero overlap and its length.
inline constexpr int kIsoNb[3][2] = {{0, 1}, {1, 1}, {1, 2}}, kIsoLen[3][2] = {{1, 7}, {8, 0}, {7, 1}};

// acc += n v[e] for term I = (i, j, l) of the shifted cell K, when its overlap n is non-zero.
template <int K, int I, typename T, typename L>
__attribute__((always_inline)) inline void isolated_term(const L* v, L& acc) {
  constexpr int kd = K / 9, kh = (K / 3) % 3, kw = K % 3, i = I >> 2, j = (I >> 1) & 1, l = I & 1;
  constexpr int n = kIsoLen[kd][i] * kIsoLen[kh][j] * kIsoLen[kw][l];
  if constexpr (n != 0) acc += v[(kIsoNb[kd][i] * 3 + kIsoNb[kh][j]) * 3 + kIsoNb[kw][l]] * static_cast<T>(n);
}

template <int K, typename T, typename L>
__attribute__((always_inline)) inline L isolated_sum(const L* v) {
  L acc = L{} * T(0);
  [&]<int... I>(std::integer_sequence<int, I...>) { (isolated_term<K, I, T>(v, acc), ...); }(
      std::make_integer_sequence<int, 8>{});
  return acc;
}

// Column of an unsplit tree whose 26 neighbours are single leaves too (or outside the grid): every
// shifted cell covers constant blocks only, so its sum is sum_e n(e, k) v_e with v_e the value of
// neighbour e and n(e, k) = prod over the axes of the overlap of the cell shifted by k - 1 with
// block e - 1 (8 for the tree itself unshifted, 7 and 1 when shifted by one); no patch needed.
// The 27 x 8 terms are unrolled at compile time (only the 125 non-zero ones are computed).
template <typename T>
void isolated_column(const Neighbours<T>& N, int64_t C, bool sums, T* row) {
  const T inv = sums ? T(1) : T(1) / T(512);
  for_lanes<T>(C, [&]<typename Ln>(int64_t c0) {
    using L = typename Ln::type;
    L v[27];
    for (int e = 0; e < 27; ++e) v[e] = Ln::load(N.base[e] + c0);
    [&]<int... K>(std::integer_sequence<int, K...>) {
      ((Ln::store(row + K * C + c0, isolated_sum<K, T>(v) * inv)), ...);
    }(std::make_integer_sequence<int, 27>{});
  });
}

// -------------------------------------------------------------------------- the contraction
// outs[m][co] = bias[co] + sum_k sum_ci xs[m][koff[k] + ci] * W[(k * C + ci) * Co + co], m < 8,
// for one vector of output channels starting at co0: 8 accumulators in registers.
template <typename T>
inline void contract8_vec(const T* const* xs, const int64_t* koff, int64_t C, int64_t Co, int64_t co0, const T* W,
                          const T* bias, T* const* outs) {
  using V = vec_t<T>;
  V acc[8];
  const V b = vload(bias + co0);
#pragma GCC unroll 8
  for (int m = 0; m < 8; ++m) acc[m] = b;
  for (int k = 0; k < 27; ++k) {
    const T* wk = W + k * C * Co + co0;
    const int64_t ko = koff[k];
    for (int64_t ci = 0; ci < C; ++ci) {
      const V wv = vload(wk + ci * Co);
#pragma GCC unroll 8
      for (int m = 0; m < 8; ++m) acc[m] += xs[m][ko + ci] * wv;
    }
  }
#pragma GCC unroll 8
  for (int m = 0; m < 8; ++m) vstore(outs[m] + co0, acc[m]);
}

template <typename T>
inline void contract8_one(const T* const* xs, const int64_t* koff, int64_t C, int64_t Co, int64_t co, const T* W,
                          const T* bias, T* const* outs) {
  T acc[8];
  for (int m = 0; m < 8; ++m) acc[m] = bias[co];
  for (int k = 0; k < 27; ++k)
    for (int64_t ci = 0; ci < C; ++ci) {
      const T wv = W[(k * C + ci) * Co + co];
      for (int m = 0; m < 8; ++m) acc[m] += xs[m][koff[k] + ci] * wv;
    }
  for (int m = 0; m < 8; ++m) outs[m][co] = acc[m];
}

// The weights as the kernels read them.  kernel picks the contraction: kGeneric (256-bit vectors
// of output channels, any C / C_out), kWide (AVX-512, 512-bit vectors of output channels: float
// with C_out % 16 == 0, double with C_out % 8 == 0) or kPairs (AVX-512, float with C_out % 8 == 0
// and even C: each 512-bit vector holds 8 output channels x 2 consecutive input channels, so that
// 8 output channels still fill the wide FMAs; W2 is W reordered to [27][C/2][C_out][2]).
enum Kernel { kGeneric = 0, kWide = 1, kPairs = 2 };

template <typename T>
struct Weights {
  const T* W;     // [27][C][Co]
  const T* W2;    // [27][C/2][Co][2] (kPairs only)
  const T* Wp;    // [Co/lanes][27][C][lanes] (kGeneric with packable(C, Co), else null)
  const T* bias;  // [Co]
  int64_t C, Co;
  Kernel kernel;
};

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define OCTREE_AVX512 __attribute__((target("arch=x86-64-v4")))

bool cpu_has_avx512() {
  static const bool ok = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
                         __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512bw");
  return ok;
}

// 512-bit registers of float / double.
template <typename T> struct Avx512;
template <> struct Avx512<float> {
  using V = __m512;
  static constexpr int width = 16;
  OCTREE_AVX512 static V load(const float* p) { return _mm512_loadu_ps(p); }
  OCTREE_AVX512 static void store(float* p, V v) { _mm512_storeu_ps(p, v); }
  OCTREE_AVX512 static V fma(float x, V w, V acc) { return _mm512_fmadd_ps(_mm512_set1_ps(x), w, acc); }
};
template <> struct Avx512<double> {
  using V = __m512d;
  static constexpr int width = 8;
  OCTREE_AVX512 static V load(const double* p) { return _mm512_loadu_pd(p); }
  OCTREE_AVX512 static void store(double* p, V v) { _mm512_storeu_pd(p, v); }
  OCTREE_AVX512 static V fma(double x, V w, V acc) { return _mm512_fmadd_pd(_mm512_set1_pd(x), w, acc); }
};

// contract8 with 512-bit vectors of output channels (C_out a multiple of the width).
template <typename T>
OCTREE_AVX512 void contract8_wide(const T* const* xs, const int64_t* koff, const Weights<T>& K, T* const* outs) {
  using A = Avx512<T>;
  const int64_t C = K.C, Co = K.Co;
  for (int64_t co0 = 0; co0 < Co; co0 += A::width) {
    typename A::V acc[8];
    const typename A::V b = A::load(K.bias + co0);
    for (int m = 0; m < 8; ++m) acc[m] = b;
    for (int k = 0; k < 27; ++k) {
      const T* wk = K.W + k * C * Co + co0;
      const int64_t ko = koff[k];
      for (int64_t ci = 0; ci < C; ++ci) {
        const typename A::V wv = A::load(wk + ci * Co);
#pragma GCC unroll 8
        for (int m = 0; m < 8; ++m) acc[m] = A::fma(xs[m][ko + ci], wv, acc[m]);
      }
    }
    for (int m = 0; m < 8; ++m) A::store(outs[m] + co0, acc[m]);
  }
}

// lane 2*co + p of acc[m] accumulates input channels of parity p for output channel co; the pair
// (x[2cp], x[2cp+1]) is broadcast as one 64-bit element.
OCTREE_AVX512 void contract8_pairs(const float* const* xs, const int64_t* koff, const Weights<float>& K, float* const* outs) {
  const int64_t C2 = K.C / 2, Co = K.Co;
  for (int64_t co0 = 0; co0 < Co; co0 += 8) {
    __m512 acc[8];
    for (int m = 0; m < 8; ++m) acc[m] = _mm512_setzero_ps();
    for (int k = 0; k < 27; ++k) {
      const float* wk = K.W2 + (k * C2 * Co + co0) * 2;
      const int64_t ko = koff[k];
      for (int64_t cp = 0; cp < C2; ++cp) {
        const __m512 wv = _mm512_loadu_ps(wk + cp * Co * 2);
#pragma GCC unroll 8
        for (int m = 0; m < 8; ++m) {
          double pair;
          __builtin_memcpy(&pair, xs[m] + ko + 2 * cp, sizeof pair);
          acc[m] = _mm512_fmadd_ps(_mm512_castpd_ps(_mm512_set1_pd(pair)), wv, acc[m]);
        }
      }
    }
    const __m256 b = _mm256_loadu_ps(K.bias + co0);
    for (int m = 0; m < 8; ++m) {
      const __m512 sum = _mm512_add_ps(acc[m], _mm512_permute_ps(acc[m], 0xB1));  // lane 2co: both parities
      _mm256_storeu_ps(outs[m] + co0, _mm256_add_ps(_mm512_castps512_ps256(_mm512_maskz_compress_ps(0x5555, sum)), b));
    }
  }
}

#endif

bool g_wide_kernels = true;  // tests switch the AVX-512 kernels off to check the generic one

// The contraction conv3x3x3 uses for C_in = C, C_out = Co on this CPU.
template <typename T>
Kernel choose_kernel(int64_t C, int64_t Co) {
#ifdef OCTREE_AVX512
  if (!g_wide_kernels || !cpu_has_avx512() || C == 0) return kGeneric;
  if (Co % Avx512<T>::width == 0) return kWide;
  if (std::is_same_v<T, float> && Co % 8 == 0 && C % 2 == 0) return kPairs;
#endif
  (void)C, (void)Co;
  return kGeneric;
}

template <typename T>
inline void contract8(const T* const* xs, const int64_t* koff, const Weights<T>& K, T* const* outs) {
#ifdef OCTREE_AVX512
  if (K.kernel == kWide) return contract8_wide(xs, koff, K, outs);
  if constexpr (std::is_same_v<T, float>)
    if (K.kernel == kPairs) return contract8_pairs(xs, koff, K, outs);
#endif
  int64_t co = 0;
  for (; co + kLanes<T> <= K.Co; co += kLanes<T>) contract8_vec(xs, koff, K.C, K.Co, co, K.W, K.bias, outs);
  for (; co < K.Co; ++co) contract8_one(xs, koff, K.C, K.Co, co, K.W, K.bias, outs);
}

// ------------------------------------------------------------------- the weight gradient
// The transposed contraction: A[(k * C + ci) * Co + co] += sum_{m < 8} xs[m][koff[k] + ci] * gs[m][co]
// (8 columns times 8 output-gradient rows, summed into a thread's [27][C][C_out] accumulator);
// the gradient rows of one vector of output channels stay in registers while the 27 C rows of A
// stream through (two partial sums per row shorten the FMA chains).
template <typename T>
inline void accumulate8(const T* const* xs, const int64_t* koff, int64_t C, int64_t Co, const T* const* gs, T* A) {
  using V = vec_t<T>;
  int64_t co0 = 0;
  for (; co0 + kLanes<T> <= Co; co0 += kLanes<T>) {
    V g[8];
#pragma GCC unroll 8
    for (int m = 0; m < 8; ++m) g[m] = vload(gs[m] + co0);
    for (int k = 0; k < 27; ++k) {
      const int64_t ko = koff[k];
      T* ak = A + k * C * Co + co0;
      for (int64_t ci = 0; ci < C; ++ci) {
        V a0 = vload(ak + ci * Co), a1 = xs[1][ko + ci] * g[1];
        a0 += xs[0][ko + ci] * g[0];
#pragma GCC unroll 3
        for (int m = 2; m < 8; m += 2) {
          a0 += xs[m][ko + ci] * g[m];
          a1 += xs[m + 1][ko + ci] * g[m + 1];
        }
        vstore(ak + ci * Co, a0 + a1);
      }
    }
  }
  for (; co0 < Co; ++co0)
    for (int k = 0; k < 27; ++k)
      for (int64_t ci = 0; ci < C; ++ci) {
        T a = T(0);
        for (int m = 0; m < 8; ++m) a += xs[m][koff[k] + ci] * gs[m][co0];
        A[(k * C + ci) * Co + co0] += a;
      }
}

// The 8 column rows a contraction reads, in the two layouts that occur: kStrided, the rows of
// cells of size >= 2 in the scratch (27 C apart), and kSiblings, the 8 size-1 siblings of a
// depth-2 cell read straight from the patch; x0 is the first row.
enum class Rows { kStrided, kSiblings };

constexpr int64_t row_off(Rows R, int m, int64_t C) {
  if (R == Rows::kStrided) return static_cast<int64_t>(m) * 27 * C;
  return static_cast<int64_t>((((m >> 2) & 1) * kP + ((m >> 1) & 1)) * kP + (m & 1)) * C;
}

// Offset of kernel offset k in a row of layout R: k C in a column row, the neighbour's place in the patch.
constexpr int64_t k_off(Rows R, int k, int64_t C) {
  if (R == Rows::kStrided) return static_cast<int64_t>(k) * C;
  return static_cast<int64_t>(pidx(k / 9, (k / 3) % 3, k % 3)) * C;
}

// --------------------------------------------- contractions with the input channels fixed
// For the channel counts of the usual networks (CC = C in {1, 8, 16, 32, 64}) the generic
// contractions are compiled with C known, so that every column value is read at a constant offset
// from one pointer (the row and kernel offsets of layout R are compile-time constants) and the
// channel loop is unrolled by 8; the weights (the weight gradient) are packed by vectors of output
// channels, [C_out / lanes][27][C][lanes], so they are read (written) sequentially too.  Same
// arithmetic in the same order as contract8_vec / accumulate8.
constexpr bool fixed_channels(int64_t C) { return C == 1 || C == 8 || C == 16 || C == 32 || C == 64; }

template <typename T>
inline bool packable(int64_t C, int64_t Co) { return fixed_channels(C) && Co > 0 && Co % kLanes<T> == 0; }

// Register blocks of the fixed-channel contractions: NR of the 8 rows (from row h) times NV vectors of
// output channels (from co0), NR * NV accumulators.  A block of 8 rows x 1 vector keeps only 8 FMA
// chains in flight and broadcasts every column value for a single FMA (9 loads per 8 FMAs), short of
// the two FMA pipes; 4 rows x 3 vectors keeps 12 chains and reuses each broadcast three times (7 loads
// per 12 FMAs): ~1.3x faster for C_out >= 24 (microbenchmark, AVX2, one core).  C_out is split into
// blocks of 3 vectors, then 2, then 1 (8 rows x 1, as before); every output is the same sum in the
// same order whichever block computes it.  The channel loop is unrolled by 2 only (as fast as by 8 in
// the microbenchmark, and it keeps the compile time of the three block shapes down).
template <typename T, int CC, Rows R, int NR, int NV>
__attribute__((always_inline)) inline void contract_block(const T* x0, const T* Wp, const T* bias, int64_t co0, int h,
                                                          T* const* outs) {
  using V = vec_t<T>;
  constexpr int Ln = kLanes<T>;
  constexpr int64_t kVec = 27 * CC * Ln;  // packed weights of one vector of output channels
  V acc[NR][NV];
#pragma GCC unroll 8
  for (int m = 0; m < NR; ++m)
#pragma GCC unroll 3
    for (int v = 0; v < NV; ++v) acc[m][v] = vload(bias + co0 + v * Ln);
  const T* wk = Wp + co0 * 27 * CC;
  for (int k = 0; k < 27; ++k, wk += CC * Ln) {
    const T* xk = x0 + k_off(R, k, CC);
#pragma GCC unroll 2
    for (int ci = 0; ci < CC; ++ci) {
      V wv[NV];
#pragma GCC unroll 3
      for (int v = 0; v < NV; ++v) wv[v] = vload(wk + v * kVec + ci * Ln);
#pragma GCC unroll 8
      for (int m = 0; m < NR; ++m) {
        const T x = xk[row_off(R, h + m, CC) + ci];
#pragma GCC unroll 3
        for (int v = 0; v < NV; ++v) acc[m][v] += x * wv[v];
      }
    }
  }
#pragma GCC unroll 8
  for (int m = 0; m < NR; ++m)
#pragma GCC unroll 3
    for (int v = 0; v < NV; ++v) vstore(outs[h + m] + co0 + v * Ln, acc[m][v]);
}

// outs[m][co] = bias[co] + sum_k sum_ci x0[row_off(m) + k_off(k) + ci] * W[k][ci][co], Wp packed.
template <typename T, int CC, Rows R>
inline void contract8_fixed(const T* x0, const T* Wp, const T* bias, int64_t Co, T* const* outs) {
  constexpr int Ln = kLanes<T>;
  int64_t co0 = 0;
  for (; co0 + 3 * Ln <= Co; co0 += 3 * Ln) {
    contract_block<T, CC, R, 4, 3>(x0, Wp, bias, co0, 0, outs);
    contract_block<T, CC, R, 4, 3>(x0, Wp, bias, co0, 4, outs);
  }
  if (co0 + 2 * Ln <= Co) {
    contract_block<T, CC, R, 4, 2>(x0, Wp, bias, co0, 0, outs);
    contract_block<T, CC, R, 4, 2>(x0, Wp, bias, co0, 4, outs);
    co0 += 2 * Ln;
  }
  if (co0 < Co) contract_block<T, CC, R, 8, 1>(x0, Wp, bias, co0, 0, outs);
}

// The weight gradient's blocks: Ap[v][k][ci] += sum_{m < NR} x[h + m][k, ci] * gs[h + m][co0 + v lanes],
// NR * NV gradient vectors in registers (4 rows x NV: 4 broadcasts and NV accumulator rows per
// NR * NV FMAs, against 8 broadcasts and one accumulator row per 8 FMAs for 8 rows x 1).
template <typename T, int CC, Rows R, int NV>
__attribute__((always_inline)) inline void accumulate_block4(const T* x0, int64_t co0, int h, const T* const* gs, T* Ap) {
  using V = vec_t<T>;
  constexpr int Ln = kLanes<T>;
  constexpr int64_t kVec = 27 * CC * Ln;
  V g[4][NV];
#pragma GCC unroll 4
  for (int m = 0; m < 4; ++m)
#pragma GCC unroll 3
    for (int v = 0; v < NV; ++v) g[m][v] = vload(gs[h + m] + co0 + v * Ln);
  T* ak = Ap + co0 * 27 * CC;
  for (int k = 0; k < 27; ++k, ak += CC * Ln) {
    const T* xk = x0 + k_off(R, k, CC);
#pragma GCC unroll 2
    for (int ci = 0; ci < CC; ++ci) {
      V a[NV];
#pragma GCC unroll 3
      for (int v = 0; v < NV; ++v) a[v] = vload(ak + v * kVec + ci * Ln);
#pragma GCC unroll 4
      for (int m = 0; m < 4; ++m) {
        const T x = xk[row_off(R, h + m, CC) + ci];
#pragma GCC unroll 3
        for (int v = 0; v < NV; ++v) a[v] += x * g[m][v];
      }
#pragma GCC unroll 3
      for (int v = 0; v < NV; ++v) vstore(ak + v * kVec + ci * Ln, a[v]);
    }
  }
}

// 8 rows x 1 vector of output channels (two partial sums per accumulator row shorten the FMA chains).
template <typename T, int CC, Rows R>
inline void accumulate_block8(const T* x0, int64_t co0, const T* const* gs, T* Ap) {
  using V = vec_t<T>;
  constexpr int Ln = kLanes<T>;
  V g[8];
#pragma GCC unroll 8
  for (int m = 0; m < 8; ++m) g[m] = vload(gs[m] + co0);
  T* ak = Ap + co0 * 27 * CC;
  for (int k = 0; k < 27; ++k, ak += CC * Ln) {
    const T* xk = x0 + k_off(R, k, CC);
#pragma GCC unroll 8
    for (int ci = 0; ci < CC; ++ci) {
      V a0 = vload(ak + ci * Ln), a1 = xk[row_off(R, 1, CC) + ci] * g[1];
      a0 += xk[row_off(R, 0, CC) + ci] * g[0];
#pragma GCC unroll 3
      for (int m = 2; m < 8; m += 2) {
        a0 += xk[row_off(R, m, CC) + ci] * g[m];
        a1 += xk[row_off(R, m + 1, CC) + ci] * g[m + 1];
      }
      vstore(ak + ci * Ln, a0 + a1);
    }
  }
}

// Ap[co / lanes][k][ci][co % lanes] += sum_{m < 8} x0[row_off(m) + k_off(k) + ci] * gs[m][co], in
// blocks of 3, 2, then 1 vector of output channels as contract8_fixed.
template <typename T, int CC, Rows R>
inline void accumulate8_fixed(const T* x0, int64_t Co, const T* const* gs, T* Ap) {
  constexpr int Ln = kLanes<T>;
  int64_t co0 = 0;
  for (; co0 + 3 * Ln <= Co; co0 += 3 * Ln) {
    accumulate_block4<T, CC, R, 3>(x0, co0, 0, gs, Ap);
    accumulate_block4<T, CC, R, 3>(x0, co0, 4, gs, Ap);
  }
  if (co0 + 2 * Ln <= Co) {
    accumulate_block4<T, CC, R, 2>(x0, co0, 0, gs, Ap);
    accumulate_block4<T, CC, R, 2>(x0, co0, 4, gs, Ap);
    co0 += 2 * Ln;
  }
  if (co0 < Co) accumulate_block8<T, CC, R>(x0, co0, gs, Ap);
}

// Runs f.template operator()<CC>() with CC = C for the fixed channel counts (fixed_channels).
template <typename F>
inline void with_fixed_channels(int64_t C, F&& f) {
  switch (C) {
    case 1: return f.template operator()<1>();
    case 8: return f.template operator()<8>();
    case 16: return f.template operator()<16>();
    case 32: return f.template operator()<32>();
    default: return f.template operator()<64>();
  }
}

template <typename T, Rows R>
inline void contract_rows(const T* x0, const int64_t* koff, const Weights<T>& K, T* const* outs) {
  if (K.Wp && K.kernel == kGeneric)
    return with_fixed_channels(K.C, [&]<int CC>() { contract8_fixed<T, CC, R>(x0, K.Wp, K.bias, K.Co, outs); });
  const T* xs[8];
  for (int m = 0; m < 8; ++m) xs[m] = x0 + row_off(R, m, K.C);
  contract8(xs, koff, K, outs);
}

// A: [27][C][C_out], or packed [C_out / lanes][27][C][lanes] (packable(C, C_out)).
template <typename T, Rows R>
inline void accumulate_rows(const T* x0, const int64_t* koff, int64_t C, int64_t Co, const T* const* gs, T* A) {
  if (packable<T>(C, Co))
    return with_fixed_channels(C, [&]<int CC>() { accumulate8_fixed<T, CC, R>(x0, Co, gs, A); });
  const T* xs[8];
  for (int m = 0; m < 8; ++m) xs[m] = x0 + row_off(R, m, C);
  accumulate8(xs, koff, C, Co, gs, A);
}

// Scratch of one thread: the patch, 8 column rows, a dummy output row.
template <typename T>
struct Scratch {
  std::vector<T> P, rows, dummy;
  Scratch(int64_t C, int64_t Co) : P(kP * kP * kP * C), rows(8 * 27 * C), dummy(std::max<int64_t>(Co, 1)) {}
};

// offsets of the 27 neighbours in the patch, and of the 8 siblings of the depth-2 cell at (pd, ph, pw)
inline void patch_offsets(int64_t C, int64_t* kpatch) {
  for (int k = 0; k < 27; ++k) kpatch[k] = pidx(k / 9, (k / 3) % 3, k % 3) * C;
}
inline void sibling_offsets(int pd, int ph, int pw, int64_t C, int64_t* off) {
  for (int m = 0; m < 8; ++m) off[m] = pidx(pd + ((m >> 2) & 1), ph + ((m >> 1) & 1), pw + (m & 1)) * C;
}

// Fills the patch of tree t and hands out its columns: cell(di, column) for every leaf of size
// >= 2 (column(row) writes its 27 C averages to row), group(di, off) for every 8 siblings of size
// 1 with data indices di .. di+7 (their patch offsets off[0..8)); di is the leaf's index in t.
template <typename T, typename Cell, typename Group>
inline void walk_tree(const View<T>& V, int64_t t, T* P, Cell&& cell, Group&& group) {
  const int64_t C = V.C;
  const int32_t* tr = V.trees + 4 * t;
  const bool split = isset(tr, 0);
  Neighbours<T> N;
  find_neighbours(V, t, N);
  if (!split && !N.any_split()) {  // in empty space: 27 constants
    cell(0, [&](T* row) { isolated_column(N, C, V.sums, row); });
    return;
  }
  fill_patch(V, N, t, P, split);
  if (!split) {
    const T* x = V.data + static_cast<int64_t>(V.prefix[t]) * C;
    cell(0, [&](T* row) { unsplit_column(P, x, C, V.sums, row); });
    return;
  }
  for_each_leaf(tr, [&](int, int di, int d, int h, int w, int s) {
    if (s > 1) cell(di, [&](T* row) { cell_column(P, d, h, w, s, C, V.sums, row); });
  });
  // size-1 leaves: the 8 siblings of each set depth-2 bit, consecutive in data order
  int di = n_leaves_of_tree(tr) - 8 * cnt1(tr, 9, 73);
  for (int p = 9; p < 73; ++p) {
    if (!isset(tr, p)) continue;
    int pd, ph, pw;
    bit_origin(p, pd, ph, pw);
    int64_t off[8];
    sibling_offsets(pd, ph, pw, C, off);
    group(di, off);
    di += 8;
  }
}

// Walks trees [t0, t1) and hands out their columns 8 at a time: cells(n, rows) after the columns
// of n <= 8 cells of size >= 2 (global leaf rows rows[0..n)) were written to S.rows (27 C apart;
// rows n..7 hold finite leftovers), and siblings(row0, x0) for the 8 size-1 siblings with global
// leaf rows row0 .. row0+7, whose columns are read from the patch at x0 (Rows::kSiblings).
template <typename T, typename Cells, typename Siblings>
inline void for_column_blocks(const View<T>& V, int64_t t0, int64_t t1, Scratch<T>& S, Cells&& cells,
                              Siblings&& siblings) {
  const int64_t K = 27 * V.C;
  int64_t rows[8];
  int n = 0;
  for (int64_t t = t0; t < t1; ++t) {
    const int64_t r0 = V.prefix[t];
    walk_tree(V, t, S.P.data(),
              [&](int di, auto&& column) {
                column(S.rows.data() + n * K);
                rows[n] = r0 + di;
                if (++n == 8) { cells(8, rows); n = 0; }
              },
              [&](int di, const int64_t* off) { siblings(r0 + di, S.P.data() + off[0]); });
  }
  if (n > 0) cells(n, rows);
}

// Fused forward of trees [t0, t1) into the output rows of those trees.
template <typename T>
inline void conv_trees(const View<T>& V, const Weights<T>& Wt, T* out, int64_t t0, int64_t t1, Scratch<T>& S) {
  const int64_t C = V.C, Co = Wt.Co;
  int64_t kpatch[27], krow[27];
  patch_offsets(C, kpatch);
  for (int k = 0; k < 27; ++k) krow[k] = k * C;
  T* outs[8];
  for_column_blocks(V, t0, t1, S,
                    [&](int n, const int64_t* rows) {  // the outputs of rows n..7 go to the dummy row
                      for (int m = 0; m < 8; ++m) outs[m] = m < n ? out + rows[m] * Co : S.dummy.data();
                      contract_rows<T, Rows::kStrided>(S.rows.data(), krow, Wt, outs);
                    },
                    [&](int64_t row0, const T* x0) {
                      for (int m = 0; m < 8; ++m) outs[m] = out + (row0 + m) * Co;
                      contract_rows<T, Rows::kSiblings>(x0, kpatch, Wt, outs);
                    });
}

// Weight gradient of trees [t0, t1): A += col^T G over their leaves, without writing col; g holds
// the output gradient rows, zero a zero row of C_out.
template <typename T>
inline void wgrad_trees(const View<T>& V, const T* g, int64_t Co, const T* zero, T* A, int64_t t0, int64_t t1,
                        Scratch<T>& S) {
  const int64_t C = V.C, K = 27 * C;
  int64_t kpatch[27], krow[27];
  patch_offsets(C, kpatch);
  for (int k = 0; k < 27; ++k) krow[k] = k * C;
  const T* gs[8];
  for_column_blocks(V, t0, t1, S,
                    [&](int n, const int64_t* rows) {  // rows n..7: zero columns times a zero gradient row
                      for (int m = 0; m < 8; ++m) {
                        if (m >= n) zero_c(S.rows.data() + m * K, K);
                        gs[m] = m < n ? g + rows[m] * Co : zero;
                      }
                      accumulate_rows<T, Rows::kStrided>(S.rows.data(), krow, C, Co, gs, A);
                    },
                    [&](int64_t row0, const T* x0) {
                      for (int m = 0; m < 8; ++m) gs[m] = g + (row0 + m) * Co;
                      accumulate_rows<T, Rows::kSiblings>(x0, kpatch, C, Co, gs, A);
                    });
}

// Columns of trees [t0, t1) into col (row r at col + (r - prefix[t0]) * 27 C; column index k * C + ci,
// the layout of weight.permute(0, 2, 3, 4, 1).reshape(C_out, -1)).
template <typename T>
inline void column_trees(const View<T>& V, int64_t t0, int64_t t1, T* col, Scratch<T>& S) {
  const int64_t C = V.C, K = 27 * C, row0 = V.prefix[t0];
  int64_t kpatch[27];
  patch_offsets(C, kpatch);
  for (int64_t t = t0; t < t1; ++t) {
    T* ct = col + (V.prefix[t] - row0) * K;
    walk_tree(V, t, S.P.data(), [&](int di, auto&& column) { column(ct + static_cast<int64_t>(di) * K); },
              [&](int di, const int64_t* off) {
                for (int m = 0; m < 8; ++m)
                  for (int k = 0; k < 27; ++k)
                    copy_c(S.P.data() + off[m] + kpatch[k], ct + static_cast<int64_t>(di + m) * K + k * C, C);
              });
  }
}

// The hot loops are compiled for several instruction sets and picked when the library loads (GCC
// function multi-versioning): the build stays portable, AVX2 / AVX-512 machines use their FMAs.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define OCTREE_HOT __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"), flatten))
#else
#define OCTREE_HOT __attribute__((flatten))
#endif

OCTREE_HOT void conv_trees_hot(const View<float>& V, const Weights<float>& W, float* out, int64_t t0, int64_t t1,
                               Scratch<float>& S) {
  conv_trees(V, W, out, t0, t1, S);
}
OCTREE_HOT void conv_trees_hot(const View<double>& V, const Weights<double>& W, double* out, int64_t t0, int64_t t1,
                               Scratch<double>& S) {
  conv_trees(V, W, out, t0, t1, S);
}
OCTREE_HOT void wgrad_trees_hot(const View<float>& V, const float* g, int64_t Co, const float* zero, float* A,
                                int64_t t0, int64_t t1, Scratch<float>& S) {
  wgrad_trees(V, g, Co, zero, A, t0, t1, S);
}
OCTREE_HOT void wgrad_trees_hot(const View<double>& V, const double* g, int64_t Co, const double* zero, double* A,
                                int64_t t0, int64_t t1, Scratch<double>& S) {
  wgrad_trees(V, g, Co, zero, A, t0, t1, S);
}
OCTREE_HOT void column_trees_hot(const View<float>& V, int64_t t0, int64_t t1, float* col, Scratch<float>& S) {
  column_trees(V, t0, t1, col, S);
}
OCTREE_HOT void column_trees_hot(const View<double>& V, int64_t t0, int64_t t1, double* col, Scratch<double>& S) {
  column_trees(V, t0, t1, col, S);
}

// Splits the trees into consecutive pieces of at most ~max_rows leaves (a tree has <= 512).
std::vector<int64_t> piece_bounds(const int32_t* prefix, int64_t nb, int64_t max_rows) {
  std::vector<int64_t> bounds{0};
  for (int64_t t = 1; t < nb; ++t)
    if (prefix[t] - prefix[bounds.back()] > max_rows - 512) bounds.push_back(t);
  bounds.push_back(nb);
  return bounds;
}

// Splits the trees into at most n_pieces consecutive pieces of about equal work for the
// tree-parallel kernels (a tree costs about as much as 24 leaves, plus its leaves), so that the threads, which
// take equal numbers of pieces, finish together.
std::vector<int64_t> balanced_bounds(const int32_t* prefix, int64_t nb, int64_t n_leaves, int64_t n_pieces) {
  const double per_piece = static_cast<double>(24 * nb + n_leaves) / static_cast<double>(std::max<int64_t>(n_pieces, 1));
  if (nb == 0) return {0};  // no pieces
  std::vector<int64_t> bounds{0};
  double acc = 0;
  for (int64_t t = 0; t < nb; ++t) {
    acc += 24 + ((t + 1 < nb ? prefix[t + 1] : n_leaves) - prefix[t]);
    if (acc >= per_piece * static_cast<double>(bounds.size()) && t + 1 < nb) bounds.push_back(t + 1);
  }
  bounds.push_back(nb);
  return bounds;
}

constexpr int64_t kPieceElems = int64_t(1) << 17;  // column-buffer elements per piece (512 KiB at float32)

// Runs f(col_piece, r0, r1) for consecutive pieces of leaves [r0, r1) in parallel; col_piece is a
// thread-local [r1 - r0, 27 C] column matrix of those leaves.  Memory: O(threads * kPieceElems).
template <typename scalar_t, typename F>
void for_column_pieces(const View<scalar_t>& V, int64_t n_leaves, const at::TensorOptions& opts, F&& f) {
  const int64_t nb = V.G.blocks(), K = 27 * V.C;
  const int64_t max_rows = std::max<int64_t>(1024, kPieceElems / std::max<int64_t>(K, 1));  // C = 0: K = 0
  const auto bounds = piece_bounds(V.prefix, nb, max_rows);
  const int64_t n_pieces = static_cast<int64_t>(bounds.size()) - 1;
  at::parallel_for(0, n_pieces, 1, [&](int64_t p0, int64_t p1) {
    at::Tensor buf = at::empty({max_rows + 512, K}, opts);
    Scratch<scalar_t> S(V.C, 0);
    for (int64_t p = p0; p < p1; ++p) {
      const int64_t t0 = bounds[p], t1 = bounds[p + 1];
      const int64_t r0 = V.prefix[t0], r1 = t1 < nb ? V.prefix[t1] : n_leaves;
      if (r1 <= r0) continue;
      column_trees_hot(V, t0, t1, buf.data_ptr<scalar_t>(), S);
      f(buf.narrow(0, 0, r1 - r0), r0, r1);
    }
  });
}

void check_weight(const at::Tensor& weight, const at::Tensor& data, const char* who) {
  check_float(weight, "weight", who);
  TORCH_CHECK_VALUE(weight.dim() == 5 && weight.size(1) == data.size(1) && weight.size(2) == 3 && weight.size(3) == 3 &&
                  weight.size(4) == 3,
              who, ": weight must have shape (C_out, C_in=", data.size(1), ", 3, 3, 3), got ", weight.sizes());
  TORCH_CHECK_TYPE(weight.scalar_type() == data.scalar_type(), who, ": weight dtype ", weight.scalar_type(),
              " differs from data dtype ", data.scalar_type());
}

// The checks of a forward convolution's arguments; returns the grid.
Grid check_conv(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                const at::Tensor& weight, const at::Tensor& bias, const char* who) {
  Grid G = check_structure(trees, prefix, grid, who);
  check_data(trees, prefix, data, who);
  check_weight(weight, data, who);
  const int64_t Co = weight.size(0);
  check_float(bias, "bias", who);
  TORCH_CHECK_VALUE(bias.dim() == 1 && bias.size(0) == Co && bias.scalar_type() == data.scalar_type(), who,
                    ": bias must have shape (", Co, ",) and data's dtype, got ", bias.sizes(), " ", bias.scalar_type());
  return G;
}

}  // namespace

bool set_wide_kernels(bool on) {
  const bool was = g_wide_kernels;
  g_wide_kernels = on;
  return was;
}

std::string conv_kernel(int64_t C, int64_t Co, const std::string& dtype) {
  static const char* names[] = {"generic", "avx512-wide", "avx512-pairs"};
  return names[dtype == "float64" ? choose_kernel<double>(C, Co) : choose_kernel<float>(C, Co)];
}

std::vector<at::Tensor> voxel_table(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid) {
  Grid G = check_structure(trees, prefix, grid, "voxel_table");
  const int64_t nb = G.blocks();
  const int32_t* t = trees.data_ptr<int32_t>();
  auto slot = at::empty({nb}, trees.options());
  const int32_t n = table_slots(t, nb, slot.data_ptr<int32_t>());
  auto rows = at::empty({static_cast<int64_t>(n) * 512}, trees.options());
  table_rows(t, prefix.data_ptr<int32_t>(), nb, slot.data_ptr<int32_t>(), rows.data_ptr<int32_t>());
  return {slot, rows};
}

at::Tensor oc2col(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                  const std::vector<at::Tensor>& table) {
  Grid G = check_structure(trees, prefix, grid, "oc2col");
  check_data(trees, prefix, data, "oc2col");
  const int64_t C = data.size(1);
  auto col = at::empty({data.size(0), 27 * C}, data.options());
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "oc2col", [&] {
    View<scalar_t> V;
    init_view(V, trees, prefix, data, G, table);
    scalar_t* cp = col.data_ptr<scalar_t>();
    const auto bounds = balanced_bounds(V.prefix, G.blocks(), data.size(0), 4 * at::get_num_threads());
    at::parallel_for(0, static_cast<int64_t>(bounds.size()) - 1, 1, [&](int64_t p0, int64_t p1) {
      Scratch<scalar_t> S(C, 0);
      for (int64_t p = p0; p < p1; ++p)
        column_trees_hot(V, bounds[p], bounds[p + 1], cp + static_cast<int64_t>(V.prefix[bounds[p]]) * 27 * C, S);
    });
  });
  return col;
}

namespace {
// The fused forward; sums: every output is the sum over its cell instead of the average (Eq. 4.10
// times |Q_i|, the adjoint's form: conv3x3x3_backward's input gradient).
at::Tensor conv_fused(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, const Grid& G,
                      const at::Tensor& weight, const at::Tensor& bias, bool sums, const std::vector<at::Tensor>& table) {
  const int64_t Co = weight.size(0), L = data.size(0);
  auto out = at::empty({L, Co}, data.options());
  const int64_t C = data.size(1);
  auto w = weight.permute({2, 3, 4, 1, 0}).contiguous();  // [kd][kh][kw][C_in][C_out]
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "conv3x3x3", [&] {
    const Kernel kernel = choose_kernel<scalar_t>(C, Co);
    at::Tensor w2;  // [27][C/2][C_out][2]
    if (kernel == kPairs) w2 = w.view({27, C / 2, 2, Co}).permute({0, 1, 3, 2}).contiguous();
    at::Tensor wp;  // [C_out/lanes][27][C][lanes]
    if (kernel == kGeneric && packable<scalar_t>(C, Co))
      wp = w.view({27 * C, Co / kLanes<scalar_t>, kLanes<scalar_t>}).permute({1, 0, 2}).contiguous();
    const Weights<scalar_t> Wt{w.data_ptr<scalar_t>(), kernel == kPairs ? w2.data_ptr<scalar_t>() : nullptr,
                               wp.defined() ? wp.data_ptr<scalar_t>() : nullptr, bias.data_ptr<scalar_t>(), C, Co, kernel};
    View<scalar_t> V;
    init_view(V, trees, prefix, data, G, table);
    V.sums = sums;
    const auto bounds = balanced_bounds(V.prefix, G.blocks(), L, 4 * at::get_num_threads());
    at::parallel_for(0, static_cast<int64_t>(bounds.size()) - 1, 1, [&](int64_t p0, int64_t p1) {
      Scratch<scalar_t> S(C, Co);
      for (int64_t p = p0; p < p1; ++p) conv_trees_hot(V, Wt, out.data_ptr<scalar_t>(), bounds[p], bounds[p + 1], S);
    });
  });
  return out;
}
}  // namespace

namespace {
// g_l / |Q_l| for every leaf row, tree by tree in one pass (|Q_l| = s_l^3 is a power of two, so
// multiplying by its reciprocal is exact: the same values as dividing by the volume column, without
// a leaf-size tensor and a broadcast division).
at::Tensor per_volume(const at::Tensor& trees, const at::Tensor& prefix, const Grid& G, const at::Tensor& g) {
  auto out = at::empty_like(g);
  const int64_t C = g.size(1);
  const int32_t* tr = trees.data_ptr<int32_t>();
  const int32_t* pr = prefix.data_ptr<int32_t>();
  AT_DISPATCH_FLOATING_TYPES(g.scalar_type(), "per_volume", [&] {
    const scalar_t* x = g.data_ptr<scalar_t>();
    scalar_t* y = out.data_ptr<scalar_t>();
    at::parallel_for(0, G.blocks(), 256, [&](int64_t b0, int64_t b1) {
      for (int64_t t = b0; t < b1; ++t) {
        const int64_t p = pr[t];
        for_each_leaf(tr + 4 * t, [&](int, int di, int, int, int, int s) {
          const scalar_t inv = scalar_t(1) / static_cast<scalar_t>(s * s * s);
          const scalar_t* xr = x + (p + di) * C;
          scalar_t* yr = y + (p + di) * C;
          for (int64_t c = 0; c < C; ++c) yr[c] = xr[c] * inv;
        });
      }
    });
  });
  return out;
}
}  // namespace

at::Tensor conv3x3x3(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                     const at::Tensor& weight, const at::Tensor& bias, const std::vector<at::Tensor>& table) {
  Grid G = check_conv(trees, prefix, data, grid, weight, bias, "conv3x3x3");
  return conv_fused(trees, prefix, data, G, weight, bias, false, table);
}

at::Tensor conv3x3x3_gemm(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                          std::vector<int64_t> grid, const at::Tensor& weight, const at::Tensor& bias,
                          const std::vector<at::Tensor>& table) {
  Grid G = check_conv(trees, prefix, data, grid, weight, bias, "conv3x3x3_gemm");
  const int64_t C = data.size(1), Co = weight.size(0), L = data.size(0);
  auto out = at::empty({L, Co}, data.options());
  auto wt = weight.permute({0, 2, 3, 4, 1}).reshape({Co, 27 * C}).t();
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "conv3x3x3_gemm", [&] {
    View<scalar_t> V;
    init_view(V, trees, prefix, data, G, table);
    const auto b2 = bias.unsqueeze(0);
    for_column_pieces(V, L, data.options(), [&](const at::Tensor& c, int64_t r0, int64_t r1) {
      auto o = out.narrow(0, r0, r1 - r0);
      at::addmm_out(o, b2, c, wt);
    });
  });
  return out;
}

std::vector<at::Tensor> conv3x3x3_backward(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                                           std::vector<int64_t> grid, const at::Tensor& weight,
                                           const at::Tensor& grad_out, bool need_data, bool need_weight,
                                           const std::vector<at::Tensor>& table) {
  Grid G = check_structure(trees, prefix, grid, "conv3x3x3_backward");
  check_data(trees, prefix, data, "conv3x3x3_backward");
  check_weight(weight, data, "conv3x3x3_backward");
  check_data(trees, prefix, grad_out, "conv3x3x3_backward (grad_out)");
  const int64_t C = data.size(1), Co = weight.size(0), L = data.size(0);
  TORCH_CHECK_VALUE(grad_out.size(1) == Co && grad_out.scalar_type() == data.scalar_type(),
              "conv3x3x3_backward: grad_out must be [n_leaves, ", Co, "] of data's dtype, got ", grad_out.sizes());
  // one voxel table for both passes (built here unless handed in)
  const std::vector<at::Tensor> tab = table.empty() && need_weight && need_data ? voxel_table(trees, prefix, grid) : table;
  // grad weight = col^T grad_out, accumulated tree by tree without writing col (wgrad_trees); one
  // accumulator per parallel chunk, summed in chunk order (deterministic for a thread count)
  at::Tensor gw;
  if (need_weight) {
    gw = at::zeros({27 * C, Co}, data.options());
    AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "conv3x3x3_backward", [&] {
      View<scalar_t> V;
      init_view(V, trees, prefix, data, G, tab);
      const auto bounds = balanced_bounds(V.prefix, G.blocks(), L, 4 * at::get_num_threads());
      const int64_t n_pieces = static_cast<int64_t>(bounds.size()) - 1;
      std::vector<at::Tensor> partial(std::max<int64_t>(n_pieces, 0));
      const scalar_t* g = grad_out.data_ptr<scalar_t>();
      at::parallel_for(0, n_pieces, 1, [&](int64_t p0, int64_t p1) {
        at::Tensor acc = at::zeros({27 * C, Co}, data.options());  // packed if packable(C, Co): see accumulate_rows
        std::vector<scalar_t> zero(std::max<int64_t>(Co, 1), scalar_t(0));
        Scratch<scalar_t> S(C, Co);
        for (int64_t p = p0; p < p1; ++p)
          wgrad_trees_hot(V, g, Co, zero.data(), acc.data_ptr<scalar_t>(), bounds[p], bounds[p + 1], S);
        partial[p0] = acc;
      });
      for (auto& p : partial) if (p.defined()) gw.add_(p);
      if (packable<scalar_t>(C, Co))  // [C_out/lanes][27 C][lanes] -> [27 C][C_out]
        gw = gw.view({Co / kLanes<scalar_t>, 27 * C, kLanes<scalar_t>}).permute({1, 0, 2}).reshape({27 * C, Co});
    });
    gw = gw.view({3, 3, 3, C, Co}).permute({4, 3, 0, 1, 2}).contiguous();
  }
  auto gb = grad_out.sum(0);
  // grad data_j = |Q_j| * conv(O with data g / |Q|, flipped and transposed W)_j: the adjoint of
  // "average over Q_i of a correlation" is "sum over Q_j of a correlation with the flipped kernel"
  // (the fused forward in its sums form, so |Q_j| is never divided out and multiplied back)
  at::Tensor gdata;
  if (need_data) {
    auto wflip = weight.flip({2, 3, 4}).transpose(0, 1).contiguous();
    auto zero = at::zeros({C}, data.options());
    gdata = conv_fused(trees, prefix, per_volume(trees, prefix, G, grad_out), G, wflip, zero, true, tab);
  }
  return {gdata, gw, gb};
}

}  // namespace octree
