// Structure-level operations: checks, oc2ten / ten2oc (Eq. 4.6-4.7), building from dense tensors,
// grid pooling (Eq. 4.11-4.12) and grid unpooling (Eq. 4.13-4.14), with backward passes.
#include "octree.h"

#include <atomic>
#include <limits>
#include <string>

namespace octree {

namespace {
constexpr int64_t kGrain = 64;  // trees per parallel_for task

const int32_t* tree_ptr(const at::Tensor& trees) { return trees.data_ptr<int32_t>(); }
}  // namespace

void check_float(const at::Tensor& x, const char* name, const char* who) {
  TORCH_CHECK_VALUE(x.device().is_cpu(), who, ": ", name, " must be a CPU tensor, got device ", x.device());
  TORCH_CHECK_TYPE(x.scalar_type() == at::kFloat || x.scalar_type() == at::kDouble, who, ": ", name,
              " must be float32 or float64, got ", x.scalar_type());
  TORCH_CHECK_VALUE(x.is_contiguous(), who, ": ", name, " must be contiguous");
}

Grid check_structure(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid, const char* who) {
  TORCH_CHECK_VALUE(grid.size() == 4, who, ": grid must be (N, D, H, W), got ", grid.size(), " entries");
  for (auto g : grid) TORCH_CHECK_VALUE(g > 0, who, ": grid entries must be > 0, got ", g);
  Grid G{grid[0], grid[1], grid[2], grid[3]};
  TORCH_CHECK_VALUE(trees.device().is_cpu() && prefix.device().is_cpu(), who, ": trees and prefix_leafs must be CPU tensors");
  TORCH_CHECK_TYPE(trees.scalar_type() == at::kInt, who, ": trees must be int32, got ", trees.scalar_type());
  TORCH_CHECK_TYPE(prefix.scalar_type() == at::kInt, who, ": prefix_leafs must be int32, got ", prefix.scalar_type());
  TORCH_CHECK_VALUE(trees.is_contiguous() && prefix.is_contiguous(), who, ": trees and prefix_leafs must be contiguous");
  TORCH_CHECK_VALUE(trees.dim() == 2 && trees.size(0) == G.blocks() && trees.size(1) == 4, who,
              ": trees must have shape [", G.blocks(), ", 4] for grid (", G.n, ", ", G.d, ", ", G.h, ", ", G.w,
              "), got ", trees.sizes());
  TORCH_CHECK_VALUE(prefix.dim() == 1 && prefix.size(0) == G.blocks(), who, ": prefix_leafs must have shape [", G.blocks(),
              "], got ", prefix.sizes());
  // Every kernel addresses data[prefix[i] + data_idx]: a set bit under an unset parent or a
  // prefix_leafs that is not the exclusive prefix sum would read or write out of bounds, so
  // both are checked here, at every entry point: one parallel pass of word operations finds the
  // first bad tree, which is then described bit by bit.
  const int32_t* t = tree_ptr(trees);
  const int32_t* pre = prefix.data_ptr<int32_t>();
  const int64_t nb = G.blocks();
  std::atomic<int64_t> first_bad{nb};
  at::parallel_for(0, nb, 4096, [&](int64_t b0, int64_t b1) {
    for (int64_t i = b0; i < b1 && i < first_bad.load(std::memory_order_relaxed); ++i) {
      const int64_t expected = i == 0 ? 0 : static_cast<int64_t>(pre[i - 1]) + n_leaves_of_tree(t + 4 * (i - 1));
      if (tree_bits_ok(t + 4 * i) && pre[i] == expected) continue;
      int64_t cur = first_bad.load();
      while (i < cur && !first_bad.compare_exchange_weak(cur, i)) {
      }
      break;
    }
  });
  const int64_t i = first_bad.load();
  if (i < nb) {
    const int32_t* ti = t + 4 * i;
    TORCH_CHECK_VALUE(ti[3] == 0 && (static_cast<uint32_t>(ti[2]) >> 9) == 0, who, ": tree ", i,
                " has bits set beyond bit 72 (words 2-3 must be zero there)");
    for (int b = 1; b < 73; ++b) {
      TORCH_CHECK_VALUE(!isset(ti, b) || isset(ti, parent_bit(b)), who, ": tree ", i, ": bit ", b,
                  " is set but its parent bit ", parent_bit(b), " is not");
    }
    const int64_t expected = i == 0 ? 0 : static_cast<int64_t>(pre[i - 1]) + n_leaves_of_tree(t + 4 * (i - 1));
    TORCH_CHECK_VALUE(false, who, ": prefix_leafs does not match the exclusive prefix sum of the leaves per "
                "tree (1 + 7 * set bits): prefix_leafs[", i, "] = ", pre[i], ", expected ", expected);
  }
  TORCH_CHECK_VALUE(static_cast<int64_t>(pre[nb - 1]) + n_leaves_of_tree(t + 4 * (nb - 1)) < (1LL << 31), who,
              ": more than 2^31 leaves");
  return G;
}

static int64_t total_leaves(const at::Tensor& trees, const at::Tensor& prefix) {
  const int64_t nb = trees.size(0);
  return static_cast<int64_t>(prefix.data_ptr<int32_t>()[nb - 1]) + n_leaves_of_tree(tree_ptr(trees) + 4 * (nb - 1));
}

void check_data(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, const char* who) {
  check_float(data, "data", who);
  TORCH_CHECK_VALUE(data.dim() == 2, who, ": data must be 2-D [n_leaves, C], got ", data.dim(), "-D");
  const int64_t nl = total_leaves(trees, prefix);
  TORCH_CHECK_VALUE(data.size(0) == nl, who, ": data must have ", nl, " rows (n_leaves of the trees), got ", data.size(0));
}

at::Tensor leaf_counts(const at::Tensor& trees) {
  TORCH_CHECK_VALUE(trees.scalar_type() == at::kInt && trees.dim() == 2 && trees.size(1) == 4 && trees.is_contiguous(),
              "leaf_counts: trees must be contiguous int32 [n_blocks, 4]");
  const int64_t nb = trees.size(0);
  auto counts = at::empty({nb}, trees.options().dtype(at::kLong));
  const int32_t* t = tree_ptr(trees);
  int64_t* c = counts.data_ptr<int64_t>();
  at::parallel_for(0, nb, 1024, [&](int64_t b0, int64_t b1) {
    for (int64_t i = b0; i < b1; ++i) c[i] = n_leaves_of_tree(t + 4 * i);
  });
  return counts;
}

at::Tensor prefix_from_counts(const at::Tensor& counts) {
  auto cs = at::cumsum(counts, 0) - counts;
  TORCH_CHECK_VALUE(counts.numel() == 0 || (cs[-1].item<int64_t>() + counts[-1].item<int64_t>()) < (1LL << 31),
              "octree: more than 2^31 leaves");
  return cs.to(at::kInt);
}

at::Tensor validate(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid) {
  check_structure(trees, prefix, grid, "validate");  // bits beyond 72, orphan bits, prefix_leafs
  return at::scalar_tensor(total_leaves(trees, prefix), at::kLong);
}

at::Tensor leaf_sizes(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid) {
  Grid G = check_structure(trees, prefix, grid, "leaf_sizes");
  auto out = at::empty({total_leaves(trees, prefix)}, trees.options());
  const int32_t* t = tree_ptr(trees);
  const int32_t* pre = prefix.data_ptr<int32_t>();
  int32_t* o = out.data_ptr<int32_t>();
  at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
    for (int64_t i = b0; i < b1; ++i) {
      int32_t* oi = o + pre[i];
      for_each_leaf(t + 4 * i, [&](int, int di, int, int, int, int s) { oi[di] = s; });
    }
  });
  return out;
}

// ---------------------------------------------------------------------------------- oc2ten / ten2oc
at::Tensor to_dense(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid) {
  Grid G = check_structure(trees, prefix, grid, "to_dense");
  check_data(trees, prefix, data, "to_dense");
  const int64_t C = data.size(1);
  const int64_t Dd = 8 * G.d, Hd = 8 * G.h, Wd = 8 * G.w;
  auto out = at::empty({G.n, C, Dd, Hd, Wd}, data.options());
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "to_dense", [&] {
    const scalar_t* x = data.data_ptr<scalar_t>();
    scalar_t* y = out.data_ptr<scalar_t>();
    const int32_t* t = tree_ptr(trees);
    const int32_t* pre = prefix.data_ptr<int32_t>();
    at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t i = b0; i < b1; ++i) {
        int64_t gn, gd, gh, gw;
        G.split(i, gn, gd, gh, gw);
        const scalar_t* xi = x + static_cast<int64_t>(pre[i]) * C;
        for_each_leaf(t + 4 * i, [&](int, int di, int d, int h, int w, int s) {
          for (int64_t c = 0; c < C; ++c) {
            const scalar_t v = xi[di * C + c];
            scalar_t* yc = y + ((gn * C + c) * Dd) * Hd * Wd;
            for (int dd = 0; dd < s; ++dd)
              for (int hh = 0; hh < s; ++hh) {
                scalar_t* row = yc + ((8 * gd + d + dd) * Hd + 8 * gh + h + hh) * Wd + 8 * gw + w;
                for (int ww = 0; ww < s; ++ww) row[ww] = v;
              }
          }
        });
      }
    });
  });
  return out;
}

static void check_dense(const at::Tensor& x, const Grid& G, int64_t C, const char* who) {
  check_float(x, "x", who);
  TORCH_CHECK_VALUE(x.dim() == 5 && x.size(0) == G.n && x.size(2) == 8 * G.d && x.size(3) == 8 * G.h && x.size(4) == 8 * G.w &&
                  (C < 0 || x.size(1) == C),
              who, ": x must have shape (N, C, 8D, 8H, 8W) = (", G.n, ", C, ", 8 * G.d, ", ", 8 * G.h, ", ", 8 * G.w,
              ") matching the structure's grid, got ", x.sizes());
}

static void check_mode(int64_t mode, const char* who) {
  TORCH_CHECK_VALUE(mode >= 0 && mode <= 2, who, ": mode must be 0 (avg), 1 (max) or 2 (sum), got ", mode);
}

at::Tensor ten2oc(const at::Tensor& x, const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                  int64_t mode) {
  Grid G = check_structure(trees, prefix, grid, "ten2oc");
  check_dense(x, G, -1, "ten2oc");
  check_mode(mode, "ten2oc");
  const int64_t C = x.size(1);
  const int64_t Dd = 8 * G.d, Hd = 8 * G.h, Wd = 8 * G.w;
  auto out = at::empty({total_leaves(trees, prefix), C}, x.options());
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "ten2oc", [&] {
    const scalar_t* xp = x.data_ptr<scalar_t>();
    scalar_t* y = out.data_ptr<scalar_t>();
    const int32_t* t = tree_ptr(trees);
    const int32_t* pre = prefix.data_ptr<int32_t>();
    at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t i = b0; i < b1; ++i) {
        int64_t gn, gd, gh, gw;
        G.split(i, gn, gd, gh, gw);
        scalar_t* yi = y + static_cast<int64_t>(pre[i]) * C;
        for_each_leaf(t + 4 * i, [&](int, int di, int d, int h, int w, int s) {
          for (int64_t c = 0; c < C; ++c) {
            const scalar_t* xc = xp + ((gn * C + c) * Dd) * Hd * Wd;
            // sums accumulate in double, so the mean of a constant cell is exact
            double acc = mode == 1 ? -std::numeric_limits<double>::infinity() : 0.0;
            for (int dd = 0; dd < s; ++dd)
              for (int hh = 0; hh < s; ++hh) {
                const scalar_t* row = xc + ((8 * gd + d + dd) * Hd + 8 * gh + h + hh) * Wd + 8 * gw + w;
                if (mode == 1) for (int ww = 0; ww < s; ++ww) acc = std::max(acc, static_cast<double>(row[ww]));
                else for (int ww = 0; ww < s; ++ww) acc += row[ww];
              }
            yi[di * C + c] = static_cast<scalar_t>(mode == 0 ? acc / (s * s * s) : acc);
          }
        });
      }
    });
  });
  return out;
}

at::Tensor ten2oc_backward(const at::Tensor& x, const at::Tensor& trees, const at::Tensor& prefix,
                           std::vector<int64_t> grid, const at::Tensor& grad_data, int64_t mode) {
  Grid G = check_structure(trees, prefix, grid, "ten2oc_backward");
  check_dense(x, G, -1, "ten2oc_backward");
  check_mode(mode, "ten2oc_backward");
  check_data(trees, prefix, grad_data, "ten2oc_backward");
  const int64_t C = x.size(1);
  TORCH_CHECK_VALUE(grad_data.size(1) == C && grad_data.scalar_type() == x.scalar_type(),
              "ten2oc_backward: grad_data must be [n_leaves, ", C, "] of x's dtype, got ", grad_data.sizes(), " ",
              grad_data.scalar_type());
  const int64_t Dd = 8 * G.d, Hd = 8 * G.h, Wd = 8 * G.w;
  auto out = at::zeros_like(x);
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "ten2oc_backward", [&] {
    const scalar_t* xp = x.data_ptr<scalar_t>();
    const scalar_t* g = grad_data.data_ptr<scalar_t>();
    scalar_t* y = out.data_ptr<scalar_t>();
    const int32_t* t = tree_ptr(trees);
    const int32_t* pre = prefix.data_ptr<int32_t>();
    at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t i = b0; i < b1; ++i) {
        int64_t gn, gd, gh, gw;
        G.split(i, gn, gd, gh, gw);
        const scalar_t* gi = g + static_cast<int64_t>(pre[i]) * C;
        for_each_leaf(t + 4 * i, [&](int, int di, int d, int h, int w, int s) {
          for (int64_t c = 0; c < C; ++c) {
            const int64_t off = ((gn * C + c) * Dd) * Hd * Wd;
            const scalar_t gv = gi[di * C + c];
            int64_t best = -1;
            scalar_t bestv = -std::numeric_limits<scalar_t>::infinity();
            const scalar_t val = mode == 0 ? gv / scalar_t(s * s * s) : gv;
            for (int dd = 0; dd < s; ++dd)
              for (int hh = 0; hh < s; ++hh) {
                const int64_t r = off + ((8 * gd + d + dd) * Hd + 8 * gh + h + hh) * Wd + 8 * gw + w;
                for (int ww = 0; ww < s; ++ww) {
                  if (mode == 1) {
                    if (best < 0 || xp[r + ww] > bestv) { best = r + ww; bestv = xp[r + ww]; }
                  } else {
                    y[r + ww] = val;
                  }
                }
              }
            if (mode == 1) y[best] = gv;
          }
        });
      }
    });
  });
  return out;
}

// ---------------------------------------------------------------------------------- from_dense
std::vector<at::Tensor> from_dense(const at::Tensor& x, double atol) {
  check_float(x, "x", "from_dense");
  TORCH_CHECK_VALUE(x.dim() == 5 && x.size(2) % 8 == 0 && x.size(3) % 8 == 0 && x.size(4) % 8 == 0 && x.size(2) > 0 &&
                  x.size(3) > 0 && x.size(4) > 0 && x.size(0) > 0,
              "from_dense: x must have shape (N, C, 8D, 8H, 8W) with sides multiples of 8, got ", x.sizes());
  TORCH_CHECK_VALUE(atol >= 0, "from_dense: atol must be >= 0, got ", atol);
  Grid G{x.size(0), x.size(2) / 8, x.size(3) / 8, x.size(4) / 8};
  const int64_t C = x.size(1);
  const int64_t Dd = 8 * G.d, Hd = 8 * G.h, Wd = 8 * G.w;
  auto trees = at::zeros({G.blocks(), 4}, x.options().dtype(at::kInt));
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "from_dense", [&] {
    const scalar_t* xp = x.data_ptr<scalar_t>();
    int32_t* tp = trees.data_ptr<int32_t>();
    const scalar_t tol = static_cast<scalar_t>(atol);
    at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t i = b0; i < b1; ++i) {
        int64_t gn, gd, gh, gw;
        G.split(i, gn, gd, gh, gw);
        // a cell is split iff some channel's range (max - min) over it exceeds atol
        auto varies = [&](int d, int h, int w, int s) {
          for (int64_t c = 0; c < C; ++c) {
            const scalar_t* xc = xp + ((gn * C + c) * Dd) * Hd * Wd;
            scalar_t lo = std::numeric_limits<scalar_t>::infinity(), hi = -lo;
            for (int dd = 0; dd < s; ++dd)
              for (int hh = 0; hh < s; ++hh) {
                const scalar_t* row = xc + ((8 * gd + d + dd) * Hd + 8 * gh + h + hh) * Wd + 8 * gw + w;
                for (int ww = 0; ww < s; ++ww) { lo = std::min(lo, row[ww]); hi = std::max(hi, row[ww]); }
              }
            if (hi - lo > tol) return true;
          }
          return false;
        };
        int32_t* t = tp + 4 * i;
        if (!varies(0, 0, 0, 8)) continue;
        setbit(t, 0);
        for (int k1 = 0; k1 < 8; ++k1) {
          int d1 = 0, h1 = 0, w1 = 0;
          child_offset(k1, 4, d1, h1, w1);
          if (!varies(d1, h1, w1, 4)) continue;
          setbit(t, child_bit(0, k1));
          for (int k2 = 0; k2 < 8; ++k2) {
            int d2 = d1, h2 = h1, w2 = w1;
            child_offset(k2, 2, d2, h2, w2);
            if (varies(d2, h2, w2, 2)) setbit(t, child_bit(child_bit(0, k1), k2));
          }
        }
      }
    });
  });
  auto prefix = prefix_from_counts(leaf_counts(trees));
  auto data = ten2oc(x, trees, prefix, {G.n, G.d, G.h, G.w}, 0);
  return {trees, prefix, data};
}

// ---------------------------------------------------------------------------------- grid pooling
// Visits the output-cell / input-cell correspondences of Eq. (4.12) for output tree `o`:
// f(out_data_idx, in_tree_idx, in_data_idx, pooled) where `pooled` means the 8 consecutive input
// leaves starting at in_data_idx are pooled into the output voxel.
template <typename F>
static void pool_pairs(const Grid& Gi, const int32_t* ti_all, const int32_t* to, int64_t o, const Grid& Go, F&& f) {
  int64_t gn, gd, gh, gw;
  Go.split(o, gn, gd, gh, gw);
  for (int k = 0; k < 8; ++k) {
    int a = 0, b = 0, c = 0;
    child_offset(k, 1, a, b, c);
    const int64_t ii = Gi.idx(gn, 2 * gd + a, 2 * gh + b, 2 * gw + c);
    const int32_t* ti = ti_all + 4 * ii;
    const int ob1 = child_bit(0, k);
    if (!isset(ti, 0)) { f(data_idx(to, ob1), ii, 0, false); continue; }
    for (int j = 0; j < 8; ++j) {
      const int ib1 = child_bit(0, j), ob2 = child_bit(ob1, j);
      if (!isset(ti, ib1)) { f(data_idx(to, ob2), ii, data_idx(ti, ib1), false); continue; }
      for (int m = 0; m < 8; ++m) {
        const int ib2 = child_bit(ib1, m), ob3 = child_bit(ob2, m);
        if (isset(ti, ib2)) f(data_idx(to, ob3), ii, data_idx(ti, child_bit(ib2, 0)), true);
        else f(data_idx(to, ob3), ii, data_idx(ti, ib2), false);
      }
    }
  }
}

static Grid pooled_grid(const Grid& G, const char* who) {
  TORCH_CHECK_VALUE(G.d % 2 == 0 && G.h % 2 == 0 && G.w % 2 == 0, who, ": grid D, H, W must be even, got (", G.d, ", ", G.h,
              ", ", G.w, ")");
  return Grid{G.n, G.d / 2, G.h / 2, G.w / 2};
}

std::vector<at::Tensor> grid_pool(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                                  std::vector<int64_t> grid, int64_t mode) {
  Grid Gi = check_structure(trees, prefix, grid, "grid_pool");
  check_data(trees, prefix, data, "grid_pool");
  TORCH_CHECK_VALUE(mode == 0 || mode == 1, "grid_pool: mode must be 0 (avg) or 1 (max), got ", mode);
  Grid Go = pooled_grid(Gi, "grid_pool");
  const int64_t C = data.size(1);
  auto otrees = at::zeros({Go.blocks(), 4}, trees.options());
  const int32_t* ti = tree_ptr(trees);
  int32_t* to = otrees.data_ptr<int32_t>();
  at::parallel_for(0, Go.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
    for (int64_t o = b0; o < b1; ++o) {
      int64_t gn, gd, gh, gw;
      Go.split(o, gn, gd, gh, gw);
      int32_t* t = to + 4 * o;
      setbit(t, 0);  // an output tree always covers 8 input trees
      for (int k = 0; k < 8; ++k) {
        int a = 0, b = 0, c = 0;
        child_offset(k, 1, a, b, c);
        const int32_t* tin = ti + 4 * Gi.idx(gn, 2 * gd + a, 2 * gh + b, 2 * gw + c);
        if (!isset(tin, 0)) continue;
        setbit(t, child_bit(0, k));
        for (int j = 0; j < 8; ++j)
          if (isset(tin, child_bit(0, j))) setbit(t, child_bit(child_bit(0, k), j));
      }
    }
  });
  auto oprefix = prefix_from_counts(leaf_counts(otrees));
  auto odata = at::empty({total_leaves(otrees, oprefix), C}, data.options());
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "grid_pool", [&] {
    const scalar_t* x = data.data_ptr<scalar_t>();
    scalar_t* y = odata.data_ptr<scalar_t>();
    const int32_t* pi = prefix.data_ptr<int32_t>();
    const int32_t* po = oprefix.data_ptr<int32_t>();
    at::parallel_for(0, Go.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t o = b0; o < b1; ++o) {
        scalar_t* yo = y + static_cast<int64_t>(po[o]) * C;
        pool_pairs(Gi, ti, to + 4 * o, o, Go, [&](int od, int64_t ii, int id, bool pooled) {
          const scalar_t* xi = x + (static_cast<int64_t>(pi[ii]) + id) * C;
          for (int64_t c = 0; c < C; ++c) {
            if (!pooled) { yo[od * C + c] = xi[c]; continue; }
            scalar_t acc = xi[c];
            for (int m = 1; m < 8; ++m) acc = mode == 1 ? std::max(acc, xi[m * C + c]) : acc + xi[m * C + c];
            yo[od * C + c] = mode == 1 ? acc : acc / scalar_t(8);
          }
        });
      }
    });
  });
  return {otrees, oprefix, odata};
}

at::Tensor grid_pool_backward(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                              std::vector<int64_t> grid, const at::Tensor& out_trees, const at::Tensor& out_prefix,
                              const at::Tensor& grad_out, int64_t mode) {
  Grid Gi = check_structure(trees, prefix, grid, "grid_pool_backward");
  check_data(trees, prefix, data, "grid_pool_backward");
  TORCH_CHECK_VALUE(mode == 0 || mode == 1, "grid_pool_backward: mode must be 0 (avg) or 1 (max), got ", mode);
  Grid Go = pooled_grid(Gi, "grid_pool_backward");
  check_structure(out_trees, out_prefix, {Go.n, Go.d, Go.h, Go.w}, "grid_pool_backward (output structure)");
  check_data(out_trees, out_prefix, grad_out, "grid_pool_backward (grad_out)");
  const int64_t C = data.size(1);
  TORCH_CHECK_VALUE(grad_out.size(1) == C && grad_out.scalar_type() == data.scalar_type(),
              "grid_pool_backward: grad_out must have ", C, " channels and data's dtype");
  auto grad = at::empty_like(data);
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "grid_pool_backward", [&] {
    const scalar_t* x = data.data_ptr<scalar_t>();
    const scalar_t* g = grad_out.data_ptr<scalar_t>();
    scalar_t* y = grad.data_ptr<scalar_t>();
    const int32_t* ti = tree_ptr(trees);
    const int32_t* to = tree_ptr(out_trees);
    const int32_t* pi = prefix.data_ptr<int32_t>();
    const int32_t* po = out_prefix.data_ptr<int32_t>();
    at::parallel_for(0, Go.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t o = b0; o < b1; ++o) {
        const scalar_t* go = g + static_cast<int64_t>(po[o]) * C;
        pool_pairs(Gi, ti, to + 4 * o, o, Go, [&](int od, int64_t ii, int id, bool pooled) {
          const int64_t base = (static_cast<int64_t>(pi[ii]) + id) * C;
          for (int64_t c = 0; c < C; ++c) {
            const scalar_t gv = go[od * C + c];
            if (!pooled) { y[base + c] = gv; continue; }
            int best = 0;
            for (int m = 0; m < 8; ++m) {
              y[base + m * C + c] = mode == 1 ? scalar_t(0) : gv / scalar_t(8);
              if (x[base + m * C + c] > x[base + best * C + c]) best = m;
            }
            if (mode == 1) y[base + best * C + c] = gv;
          }
        });
      }
    });
  });
  return grad;
}

// ---------------------------------------------------------------------------------- grid unpooling
std::vector<at::Tensor> unpool_structure(const at::Tensor& trees, std::vector<int64_t> grid) {
  TORCH_CHECK_VALUE(grid.size() == 4, "grid_unpool: grid must be (N, D, H, W)");
  Grid Gi{grid[0], grid[1], grid[2], grid[3]};
  TORCH_CHECK_VALUE(trees.scalar_type() == at::kInt && trees.is_contiguous() && trees.dim() == 2 &&
                  trees.size(0) == Gi.blocks() && trees.size(1) == 4,
              "grid_unpool: trees must be contiguous int32 [", Gi.blocks(), ", 4]");
  Grid Go{Gi.n, 2 * Gi.d, 2 * Gi.h, 2 * Gi.w};
  auto otrees = at::zeros({Go.blocks(), 4}, trees.options());
  const int32_t* ti = tree_ptr(trees);
  int32_t* to = otrees.data_ptr<int32_t>();
  at::parallel_for(0, Go.blocks(), 1024, [&](int64_t b0, int64_t b1) {
    for (int64_t o = b0; o < b1; ++o) {
      int64_t gn, gd, gh, gw;
      Go.split(o, gn, gd, gh, gw);
      const int32_t* tin = ti + 4 * Gi.idx(gn, gd / 2, gh / 2, gw / 2);
      const int ib1 = 1 + (gd % 2) * 4 + (gh % 2) * 2 + (gw % 2);
      if (!isset(tin, ib1)) continue;  // covers an unset root too (children of unset bits are unset)
      int32_t* t = to + 4 * o;
      setbit(t, 0);
      for (int k = 0; k < 8; ++k)
        if (isset(tin, child_bit(ib1, k))) setbit(t, child_bit(0, k));
    }
  });
  return {otrees, prefix_from_counts(leaf_counts(otrees))};
}

// Visits, for input tree ii, every leaf of its 8 output trees: f(out_row, in_row).
template <typename F>
static void unpool_pairs(const Grid& Gi, const Grid& Go, const int32_t* ti, const int32_t* pi, const int32_t* to,
                         const int32_t* po, int64_t ii, F&& f) {
  int64_t gn, gd, gh, gw;
  Gi.split(ii, gn, gd, gh, gw);
  const int32_t* tin = ti + 4 * ii;
  for (int k = 0; k < 8; ++k) {
    int a = 0, b = 0, c = 0;
    child_offset(k, 1, a, b, c);
    const int64_t o = Go.idx(gn, 2 * gd + a, 2 * gh + b, 2 * gw + c);
    for_each_leaf(to + 4 * o, [&](int, int di, int d, int h, int w, int) {
      // input voxel containing the output leaf's first voxel (Eq. 4.14: floor of half the index)
      const int ibit = voxel_bit(tin, (8 * a + d) / 2, (8 * b + h) / 2, (8 * c + w) / 2);
      f(static_cast<int64_t>(po[o]) + di, static_cast<int64_t>(pi[ii]) + data_idx(tin, ibit));
    });
  }
}

at::Tensor grid_unpool(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data, std::vector<int64_t> grid,
                       const at::Tensor& out_trees, const at::Tensor& out_prefix) {
  Grid Gi = check_structure(trees, prefix, grid, "grid_unpool");
  check_data(trees, prefix, data, "grid_unpool");
  Grid Go{Gi.n, 2 * Gi.d, 2 * Gi.h, 2 * Gi.w};
  check_structure(out_trees, out_prefix, {Go.n, Go.d, Go.h, Go.w}, "grid_unpool (guide)");
  const int64_t C = data.size(1);
  auto out = at::empty({total_leaves(out_trees, out_prefix), C}, data.options());
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "grid_unpool", [&] {
    const scalar_t* x = data.data_ptr<scalar_t>();
    scalar_t* y = out.data_ptr<scalar_t>();
    at::parallel_for(0, Gi.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t ii = b0; ii < b1; ++ii)
        unpool_pairs(Gi, Go, tree_ptr(trees), prefix.data_ptr<int32_t>(), tree_ptr(out_trees),
                     out_prefix.data_ptr<int32_t>(), ii, [&](int64_t orow, int64_t irow) {
                       for (int64_t c = 0; c < C; ++c) y[orow * C + c] = x[irow * C + c];
                     });
    });
  });
  return out;
}

at::Tensor grid_unpool_backward(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                                const at::Tensor& out_trees, const at::Tensor& out_prefix, const at::Tensor& grad_out) {
  Grid Gi = check_structure(trees, prefix, grid, "grid_unpool_backward");
  Grid Go{Gi.n, 2 * Gi.d, 2 * Gi.h, 2 * Gi.w};
  check_structure(out_trees, out_prefix, {Go.n, Go.d, Go.h, Go.w}, "grid_unpool_backward (output structure)");
  check_data(out_trees, out_prefix, grad_out, "grid_unpool_backward (grad_out)");
  const int64_t C = grad_out.size(1);
  auto grad = at::zeros({total_leaves(trees, prefix), C}, grad_out.options());
  AT_DISPATCH_FLOATING_TYPES(grad_out.scalar_type(), "grid_unpool_backward", [&] {
    const scalar_t* g = grad_out.data_ptr<scalar_t>();
    scalar_t* y = grad.data_ptr<scalar_t>();
    at::parallel_for(0, Gi.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t ii = b0; ii < b1; ++ii)
        unpool_pairs(Gi, Go, tree_ptr(trees), prefix.data_ptr<int32_t>(), tree_ptr(out_trees),
                     out_prefix.data_ptr<int32_t>(), ii, [&](int64_t orow, int64_t irow) {
                       for (int64_t c = 0; c < C; ++c) y[irow * C + c] += g[orow * C + c];
                     });
    });
  });
  return grad;
}

}  // namespace octree

namespace octree {

// ---------------------------------------------------------------------------------- refining / lookups
at::Tensor refine_data(const at::Tensor& trees, const at::Tensor& prefix, const at::Tensor& data,
                       std::vector<int64_t> grid, const at::Tensor& new_trees, const at::Tensor& new_prefix) {
  Grid G = check_structure(trees, prefix, grid, "refine_data");
  check_data(trees, prefix, data, "refine_data");
  check_structure(new_trees, new_prefix, grid, "refine_data (refined structure)");
  const int64_t C = data.size(1);
  auto out = at::empty({total_leaves(new_trees, new_prefix), C}, data.options());
  AT_DISPATCH_FLOATING_TYPES(data.scalar_type(), "refine_data", [&] {
    const scalar_t* x = data.data_ptr<scalar_t>();
    scalar_t* y = out.data_ptr<scalar_t>();
    const int32_t* to = tree_ptr(trees);
    const int32_t* tn = tree_ptr(new_trees);
    const int32_t* po = prefix.data_ptr<int32_t>();
    const int32_t* pn = new_prefix.data_ptr<int32_t>();
    at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
      for (int64_t i = b0; i < b1; ++i) {
        const int32_t* told = to + 4 * i;
        for_each_leaf(tn + 4 * i, [&](int, int di, int d, int h, int w, int) {
          // the old leaf containing the new leaf's first voxel (the new structure refines the old)
          const int64_t src = static_cast<int64_t>(po[i]) + data_idx(told, voxel_bit(told, d, h, w));
          std::copy(x + src * C, x + (src + 1) * C, y + (static_cast<int64_t>(pn[i]) + di) * C);
        });
      }
    });
  });
  return out;
}

at::Tensor voxel_rows(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                      const at::Tensor& coords) {
  Grid G = check_structure(trees, prefix, grid, "voxel_rows");
  TORCH_CHECK_TYPE(coords.scalar_type() == at::kLong, "voxel_rows: coords must be int64, got ", coords.scalar_type());
  TORCH_CHECK_VALUE(coords.dim() == 2 && coords.size(1) == 4 && coords.is_contiguous(),
                    "voxel_rows: coords must be contiguous [P, 4] (n, d, h, w), got ", coords.sizes());
  const int64_t P = coords.size(0);
  auto out = at::empty({P}, coords.options());
  const int64_t* c = coords.data_ptr<int64_t>();
  int64_t* o = out.data_ptr<int64_t>();
  const int32_t* t = tree_ptr(trees);
  const int32_t* pre = prefix.data_ptr<int32_t>();
  for (int64_t p = 0; p < P; ++p) {
    const int64_t n = c[4 * p], d = c[4 * p + 1], h = c[4 * p + 2], w = c[4 * p + 3];
    TORCH_CHECK_VALUE(n >= 0 && n < G.n && d >= 0 && d < 8 * G.d && h >= 0 && h < 8 * G.h && w >= 0 && w < 8 * G.w,
                      "voxel_rows: voxel (", n, ", ", d, ", ", h, ", ", w, ") lies outside the grid");
    const int64_t ti = G.idx(n, d >> 3, h >> 3, w >> 3);
    o[p] = pre[ti] + data_idx(t + 4 * ti, voxel_bit(t + 4 * ti, d & 7, h & 7, w & 7));
  }
  return out;
}

// ------------------------------------------------------------------ occupancy grids (§4.4.1)
// The finest-level structure of a bool occupancy grid in one pass: a cell of depth 0, 1 or 2 is
// split iff one of its voxels is occupied; the data is 1 for occupied voxels (all size-1 leaves)
// and 0 elsewhere (a larger leaf holds no occupied voxel, so its average is 0).
std::vector<at::Tensor> from_occupancy(const at::Tensor& occ) {
  TORCH_CHECK_VALUE(occ.device().is_cpu(), "from_occupancy: occ must be a CPU tensor");
  TORCH_CHECK_TYPE(occ.scalar_type() == at::kBool, "from_occupancy: occ must be bool, got ", occ.scalar_type());
  TORCH_CHECK_VALUE(occ.is_contiguous() && occ.dim() == 4 && occ.size(0) > 0 && occ.size(1) > 0 && occ.size(2) > 0 &&
                        occ.size(3) > 0 && occ.size(1) % 8 == 0 && occ.size(2) % 8 == 0 && occ.size(3) % 8 == 0,
                    "from_occupancy: occ must be contiguous (N, 8D, 8H, 8W) with sides positive multiples of 8, got ",
                    occ.sizes());
  Grid G{occ.size(0), occ.size(1) / 8, occ.size(2) / 8, occ.size(3) / 8};
  const int64_t Hd = 8 * G.h, Wd = 8 * G.w;
  const bool* op = occ.data_ptr<bool>();
  auto voxel = [&](int64_t i, int d, int h, int w) {  // local voxel (d, h, w) of tree i
    int64_t gn, gd, gh, gw;
    G.split(i, gn, gd, gh, gw);
    return op[((gn * 8 * G.d + 8 * gd + d) * Hd + 8 * gh + h) * Wd + 8 * gw + w];
  };
  auto trees = at::zeros({G.blocks(), 4}, occ.options().dtype(at::kInt));
  int32_t* tp = trees.data_ptr<int32_t>();
  at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
    for (int64_t i = b0; i < b1; ++i) {
      int64_t gn, gd, gh, gw;
      G.split(i, gn, gd, gh, gw);
      int32_t* t = tp + 4 * i;
      for (int d = 0; d < 8; ++d)
        for (int h = 0; h < 8; ++h) {
          const bool* row = op + ((gn * 8 * G.d + 8 * gd + d) * Hd + 8 * gh + h) * Wd + 8 * gw;
          for (int w = 0; w < 8; ++w) {
            if (!row[w]) continue;
            const int b1 = 1 + ((d >> 2) << 2) + ((h >> 2) << 1) + (w >> 2);
            setbit(t, 0);
            setbit(t, b1);
            setbit(t, child_bit(b1, (((d >> 1) & 1) << 2) + (((h >> 1) & 1) << 1) + ((w >> 1) & 1)));
          }
        }
    }
  });
  auto prefix = prefix_from_counts(leaf_counts(trees));
  auto data = at::zeros({total_leaves(trees, prefix), 1}, occ.options().dtype(at::kFloat));
  float* dp = data.data_ptr<float>();
  const int32_t* pre = prefix.data_ptr<int32_t>();
  at::parallel_for(0, G.blocks(), kGrain, [&](int64_t b0, int64_t b1) {
    for (int64_t i = b0; i < b1; ++i) {
      const int32_t* t = tp + 4 * i;
      if (!isset(t, 0)) continue;
      for_each_leaf(t, [&](int, int di, int d, int h, int w, int s) {
        if (s == 1 && voxel(i, d, h, w)) dp[pre[i] + di] = 1.0f;
      });
    }
  });
  return {trees, prefix, data};
}

// ------------------------------------------------------------------ batch normalisation over leaves
// nn.BatchNorm3d on oc2ten(O) in terms of leaves: every statistic weights leaf l by its volume
// v_l = s_l^3, M = sum_l v_l (training mode; §4.4.1).  Sums are taken in double over fixed blocks of
// leaves and added in block order, so the result does not depend on the number of threads.
namespace {
constexpr int64_t kBnBlock = 2048;  // leaves per partial sum

// v_l = s_l^3 of every leaf (the cell volume of Eq. 4.10's averages), from leaf_sizes
template <typename T>
std::vector<T> leaf_volumes(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid) {
  const auto sizes = leaf_sizes(trees, prefix, std::move(grid));
  const int32_t* sp = sizes.data_ptr<int32_t>();
  std::vector<T> vol(static_cast<size_t>(sizes.numel()));
  for (size_t l = 0; l < vol.size(); ++l) vol[l] = static_cast<T>(sp[l] * sp[l] * sp[l]);
  return vol;
}

// out[c] = sum_l f(l, c) over all leaves, blockwise in double, blocks added in order
template <typename F>
std::vector<double> leaf_sums(int64_t L, int64_t C, int64_t n_sums, F&& f) {
  const int64_t nblk = (L + kBnBlock - 1) / kBnBlock;
  std::vector<double> part(static_cast<size_t>(nblk * n_sums * C), 0.0);
  at::parallel_for(0, nblk, 1, [&](int64_t k0, int64_t k1) {
    for (int64_t k = k0; k < k1; ++k) f(k * kBnBlock, std::min(L, (k + 1) * kBnBlock), part.data() + k * n_sums * C);
  });
  std::vector<double> out(static_cast<size_t>(n_sums * C), 0.0);
  for (int64_t k = 0; k < nblk; ++k)
    for (int64_t j = 0; j < n_sums * C; ++j) out[j] += part[k * n_sums * C + j];
  return out;
}
}  // namespace

std::vector<at::Tensor> batch_norm_forward(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                                           const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias,
                                           double eps) {
  Grid G = check_structure(trees, prefix, grid, "batch_norm_forward");
  check_data(trees, prefix, x, "batch_norm_forward");
  const int64_t L = x.size(0), C = x.size(1);
  for (const auto* p : {&weight, &bias}) {
    check_float(*p, "weight/bias", "batch_norm_forward");
    TORCH_CHECK_VALUE(p->dim() == 1 && p->size(0) == C && p->scalar_type() == x.scalar_type(),
                      "batch_norm_forward: weight and bias must be [", C, "] of the data's dtype, got ", p->sizes());
  }
  auto y = at::empty_like(x);
  auto mean = at::empty({C}, x.options()), var = at::empty({C}, x.options()), invstd = at::empty({C}, x.options());
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "batch_norm_forward", [&] {
    const auto vol = leaf_volumes<scalar_t>(trees, prefix, grid);
    const scalar_t* xp = x.data_ptr<scalar_t>();
    const double M = 512.0 * G.blocks();  // sum_l v_l: the leaves tile every tree's 8^3 voxels
    const auto s1 = leaf_sums(L, C, 1, [&](int64_t l0, int64_t l1, double* o) {
      for (int64_t l = l0; l < l1; ++l) {
        const double v = vol[l];
        const scalar_t* xl = xp + l * C;
        for (int64_t c = 0; c < C; ++c) o[c] += v * xl[c];
      }
    });
    std::vector<double> mu(C);
    for (int64_t c = 0; c < C; ++c) mu[c] = M > 0 ? s1[c] / M : 0.0;
    const auto s2 = leaf_sums(L, C, 1, [&](int64_t l0, int64_t l1, double* o) {  // two-pass variance
      for (int64_t l = l0; l < l1; ++l) {
        const double v = vol[l];
        const scalar_t* xl = xp + l * C;
        for (int64_t c = 0; c < C; ++c) { const double d = xl[c] - mu[c]; o[c] += v * d * d; }
      }
    });
    scalar_t* mp = mean.data_ptr<scalar_t>();
    scalar_t* vp = var.data_ptr<scalar_t>();
    scalar_t* rp = invstd.data_ptr<scalar_t>();
    std::vector<scalar_t> a(C), b(C);  // y = a x + b
    const scalar_t* w = weight.data_ptr<scalar_t>();
    const scalar_t* bb = bias.data_ptr<scalar_t>();
    for (int64_t c = 0; c < C; ++c) {
      const double vr = M > 0 ? s2[c] / M : 0.0, r = 1.0 / std::sqrt(vr + eps);
      mp[c] = static_cast<scalar_t>(mu[c]);
      vp[c] = static_cast<scalar_t>(vr);
      rp[c] = static_cast<scalar_t>(r);
      a[c] = static_cast<scalar_t>(w[c] * r);
      b[c] = static_cast<scalar_t>(bb[c] - w[c] * r * mu[c]);
    }
    scalar_t* yp = y.data_ptr<scalar_t>();
    at::parallel_for(0, L, 4096, [&](int64_t l0, int64_t l1) {
      for (int64_t l = l0; l < l1; ++l)
        for (int64_t c = 0; c < C; ++c) yp[l * C + c] = a[c] * xp[l * C + c] + b[c];
    });
  });
  return {y, mean, var, invstd};
}

std::vector<at::Tensor> batch_norm_backward(const at::Tensor& trees, const at::Tensor& prefix, std::vector<int64_t> grid,
                                            const at::Tensor& x, const at::Tensor& grad_y, const at::Tensor& mean,
                                            const at::Tensor& invstd, const at::Tensor& weight, bool need_x) {
  Grid G = check_structure(trees, prefix, grid, "batch_norm_backward");
  check_data(trees, prefix, x, "batch_norm_backward");
  check_data(trees, prefix, grad_y, "batch_norm_backward (grad_y)");
  const int64_t L = x.size(0), C = x.size(1);
  TORCH_CHECK_VALUE(grad_y.size(1) == C && grad_y.scalar_type() == x.scalar_type(),
                    "batch_norm_backward: grad_y must be [n_leaves, ", C, "] of the data's dtype");
  for (const auto* p : {&mean, &invstd, &weight}) {
    check_float(*p, "mean/invstd/weight", "batch_norm_backward");
    TORCH_CHECK_VALUE(p->dim() == 1 && p->size(0) == C && p->scalar_type() == x.scalar_type(),
                      "batch_norm_backward: mean, invstd and weight must be [", C, "] of the data's dtype");
  }
  auto gw = at::empty({C}, x.options()), gb = at::empty({C}, x.options());
  at::Tensor gx;
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "batch_norm_backward", [&] {
    const scalar_t* xp = x.data_ptr<scalar_t>();
    const scalar_t* gp = grad_y.data_ptr<scalar_t>();
    const scalar_t* mp = mean.data_ptr<scalar_t>();
    const scalar_t* rp = invstd.data_ptr<scalar_t>();
    // sum_l g_l and sum_l g_l xhat_l (unweighted: the loss sees every leaf once)
    const auto s = leaf_sums(L, C, 2, [&](int64_t l0, int64_t l1, double* o) {
      for (int64_t l = l0; l < l1; ++l)
        for (int64_t c = 0; c < C; ++c) {
          const double g = gp[l * C + c];
          o[c] += g;
          o[C + c] += g * ((xp[l * C + c] - mp[c]) * rp[c]);
        }
    });
    scalar_t* gwp = gw.data_ptr<scalar_t>();
    scalar_t* gbp = gb.data_ptr<scalar_t>();
    for (int64_t c = 0; c < C; ++c) { gbp[c] = static_cast<scalar_t>(s[c]); gwp[c] = static_cast<scalar_t>(s[C + c]); }
    if (!need_x) return;
    const auto vol = leaf_volumes<scalar_t>(trees, prefix, grid);
    const double M = 512.0 * G.blocks();  // sum_l v_l: the leaves tile every tree's 8^3 voxels
    // dL/dx_l = gamma r (g_l - v_l / M (sum g + xhat_l sum g xhat))
    const scalar_t* w = weight.data_ptr<scalar_t>();
    std::vector<scalar_t> k(C), sg(C), sgx(C);
    for (int64_t c = 0; c < C; ++c) {
      k[c] = static_cast<scalar_t>(w[c] * rp[c]);
      sg[c] = static_cast<scalar_t>(M > 0 ? s[c] / M : 0.0);
      sgx[c] = static_cast<scalar_t>(M > 0 ? s[C + c] / M : 0.0);
    }
    gx = at::empty_like(x);
    scalar_t* gxp = gx.data_ptr<scalar_t>();
    at::parallel_for(0, L, 4096, [&](int64_t l0, int64_t l1) {
      for (int64_t l = l0; l < l1; ++l) {
        const scalar_t v = vol[l];
        for (int64_t c = 0; c < C; ++c) {
          const scalar_t xh = (xp[l * C + c] - mp[c]) * rp[c];
          gxp[l * C + c] = k[c] * (gp[l * C + c] - v * (sg[c] + xh * sgx[c]));
        }
      }
    });
  });
  return {gx, gw, gb};
}

}  // namespace octree
