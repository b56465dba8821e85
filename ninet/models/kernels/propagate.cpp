// NDP's sample-and-propagate (Eq. 4–6) in one pass over the pixels:
//   d_i, c_i = bilinear samples of disparity and confidence at p + p_i + Δp_i (zeros outside),
//   w_i = a_i c_i, norm = max(floor, Σ_i |w_i|) (Eq. 5), out = d + Σ_i w_i (d_i − d) / norm (Eq. 6).
// Sampling follows grid_sample(bilinear, padding_mode="zeros", align_corners=True) in pixel coordinates.
#include "common.h"

#include <ATen/Dispatch.h>
#include <ATen/ops/empty.h>
#include <ATen/ops/empty_like.h>

#include <vector>

namespace ninet_kernels {
namespace {

constexpr int kNeighbours = 8;
// (dy, dx) of the 8 neighbours p_i of the 3×3 window, row-major without the centre
constexpr int kNy[kNeighbours] = {-1, -1, -1, 0, 0, 1, 1, 1};
constexpr int kNx[kNeighbours] = {-1, 0, 1, -1, 1, -1, 0, 1};

template <typename A>
inline A sign(A v) {
  return v > A(0) ? A(1) : (v < A(0) ? A(-1) : v);  // sgn(0) = 0 as in abs' gradient
}

// One batch item's planes and the per-row scratch shared by the forward and the backward pass.
template <typename A>
struct RowState {
  const A *d, *aff, *off;  // this item's (1, H, W), (8, H, W), (8, 2, H, W) planes
  const A *dmap, *cmap;    // its disparity and confidence planes as sampled: dmap[-1] = cmap[-1] = 0
  int64_t H, W;
  RowCorners<A> corners;
  std::unique_ptr<A[]> num, sum;  // Σ_i w_i (d_i − d), Σ_i |w_i| along the row

  // d_pad, c_pad: the (B, H*W) disparity and confidence from zero_prefixed
  RowState(const A* d_, const A* d_pad, const A* c_pad, const A* a_, const A* o_, int64_t b, int64_t H_, int64_t W_)
      : d(d_ + b * H_ * W_), aff(a_ + b * kNeighbours * H_ * W_), off(o_ + b * kNeighbours * 2 * H_ * W_),
        dmap(d_pad + b * (H_ * W_ + 1) + 1), cmap(c_pad + b * (H_ * W_ + 1) + 1), H(H_), W(W_), corners(W_),
        num(new A[W_]), sum(new A[W_]) {}

  // The corners of neighbour i along row y.
  void neighbour(int64_t y, int i) {
    const A* oy = off + int64_t(2 * i) * H * W + y * W;
    corners.compute(A(y + kNy[i]), oy, A(kNx[i]), oy + H * W, H, W);
  }

  // num and sum of row y (the Eq. 5–6 sums), one vectorisable loop per neighbour.
  void sums(int64_t y) {
    for (int64_t x = 0; x < W; ++x) num[x] = sum[x] = A(0);
    for (int i = 0; i < kNeighbours; ++i) {
      neighbour(y, i);
      accumulate_neighbour(dmap, cmap, corners.index[0].get(), corners.index[1].get(), corners.index[2].get(),
                           corners.index[3].get(), corners.weight[0].get(), corners.weight[1].get(),
                           corners.weight[2].get(), corners.weight[3].get(), aff + int64_t(i) * H * W + y * W,
                           d + y * W, num.get(), sum.get(), W);
    }
  }

  // num += w_i (d_i − d), sum += |w_i| with w_i = a_i c_i: a free function with restrict pointers so the
  // corner gathers vectorise (GCC does not vectorise them inlined into the member above)
  static void accumulate_neighbour(const A* __restrict__ dmap, const A* __restrict__ cmap, const int32_t* i0,
                                   const int32_t* i1, const int32_t* i2, const int32_t* i3, const A* w0,
                                   const A* w1, const A* w2, const A* w3, const A* __restrict__ a,
                                   const A* __restrict__ dp, A* __restrict__ n, A* __restrict__ s, int64_t W) {
    for (int64_t x = 0; x < W; ++x) {
      const A di = w0[x] * dmap[i0[x]] + w1[x] * dmap[i1[x]] +
                   w2[x] * dmap[i2[x]] + w3[x] * dmap[i3[x]];
      const A ci = w0[x] * cmap[i0[x]] + w1[x] * cmap[i1[x]] +
                   w2[x] * cmap[i2[x]] + w3[x] * cmap[i3[x]];
      const A wi = a[x] * ci;
      s[x] += std::abs(wi);
      n[x] += wi * (di - dp[x]);
    }
  }
};

template <typename A>
inline A clamp_min(A v, A floor) {
  return v < floor ? floor : v;  // a NaN stays NaN, as in torch.clamp_min
}

template <typename A>
void propagate_kernel(const A* d, const A* conf, const A* aff, const A* off, A* out, int64_t B, int64_t H,
                      int64_t W, A floor) {
  const auto d_pad = zero_prefixed(d, B, H * W), c_pad = zero_prefixed(conf, B, H * W);
  at::parallel_for(0, B * H, row_grain(W * kNeighbours * 8), [&](int64_t begin, int64_t end) {
    std::unique_ptr<RowState<A>> state;
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / H, y = row % H;
      if (!state || state->d != d + b * H * W)
        state.reset(new RowState<A>(d, d_pad.get(), c_pad.get(), aff, off, b, H, W));
      state->sums(y);
      const A* dp = state->d + y * W;
      A* o = out + row * W;
      for (int64_t x = 0; x < W; ++x) o[x] = dp[x] + state->num[x] / clamp_min(state->sum[x], floor);  // Eq. 6
    }
  });
}

// The corner values of one neighbour along a row, gathered into values (8, W): disparity at the four
// corners, then confidence (a loop of plain gathers: GCC vectorises it, not gathers mixed into the maths).
template <typename A>
void gather_corners(const A* __restrict__ dmap, const A* __restrict__ cmap, const RowCorners<A>& cr,
                    A* __restrict__ values, int64_t W) {
  for (int j = 0; j < 4; ++j) {
    const int32_t* __restrict__ idx = cr.index[j].get();
    A* __restrict__ dv = values + j * W;
    A* __restrict__ cv = values + (4 + j) * W;
    for (int64_t x = 0; x < W; ++x) {
      dv[x] = dmap[idx[x]];
      cv[x] = cmap[idx[x]];
    }
  }
}

// The gradients of one neighbour i along a row from its gathered corner values (8, W), in one
// vectorisable loop: grad_aff and grad_off written, sum_w += w_i, and the gradients of the sampled
// disparity and confidence d_i, c_i in grad_di, grad_ci (W) for the scalar scatter that follows.
template <typename A>
void neighbour_gradients(const A* __restrict__ v, const A* __restrict__ w0, const A* __restrict__ w1,
                         const A* __restrict__ w2, const A* __restrict__ w3, const A* __restrict__ fy_row,
                         const A* __restrict__ fx_row, bool grad_y, bool grad_x, const A* __restrict__ a,
                         const A* __restrict__ dp, const A* __restrict__ g_num, const A* __restrict__ g_sum,
                         A* __restrict__ sum_w, A* __restrict__ ga, A* __restrict__ goy, A* __restrict__ gox,
                         A* __restrict__ grad_di, A* __restrict__ grad_ci, int64_t W) {
  for (int64_t x = 0; x < W; ++x) {
    const A d0 = v[x], d1 = v[W + x], d2 = v[2 * W + x], d3 = v[3 * W + x];
    const A c0 = v[4 * W + x], c1 = v[5 * W + x], c2 = v[6 * W + x], c3 = v[7 * W + x];
    const A di = w0[x] * d0 + w1[x] * d1 + w2[x] * d2 + w3[x] * d3;
    const A ci = w0[x] * c0 + w1[x] * c1 + w2[x] * c2 + w3[x] * c3;
    const A wi = a[x] * ci;
    const A g_w = g_num[x] * (di - dp[x]) + g_sum[x] * sign(wi);
    const A g_di = g_num[x] * wi, g_ci = g_w * a[x];
    sum_w[x] += wi;
    ga[x] = g_w * ci;
    const A fy = fy_row[x], fx = fx_row[x];
    const A dd_fy = (A(1) - fx) * (d2 - d0) + fx * (d3 - d1), dd_fx = (A(1) - fy) * (d1 - d0) + fy * (d3 - d2);
    const A dc_fy = (A(1) - fx) * (c2 - c0) + fx * (c3 - c1), dc_fx = (A(1) - fy) * (c1 - c0) + fy * (c3 - c2);
    goy[x] = grad_y ? g_di * dd_fy + g_ci * dc_fy : A(0);
    gox[x] = grad_x ? g_di * dd_fx + g_ci * dc_fx : A(0);
    grad_di[x] = g_di;
    grad_ci[x] = g_ci;
  }
}

// grad_maps: (B, H*W, 2) interleaved gradients of the sampled disparity and confidence.
template <typename A>
void propagate_backward_kernel(const A* grad_out, const A* d, const A* conf, const A* aff, const A* off,
                               A* grad_d, A* grad_maps, A* grad_aff, A* grad_off, int64_t B, int64_t H, int64_t W,
                               A floor) {
  const int64_t HW = H * W;
  const auto d_pad = zero_prefixed(d, B, HW), c_pad = zero_prefixed(conf, B, HW);
  const int64_t row_work = W * kNeighbours * 16;
  parallel_scatter<A>(B, H, HW * 2, row_work, grad_maps, [&](int64_t b, int64_t y_begin, int64_t y_end, A* dst) {
    RowState<A> st(d, d_pad.get(), c_pad.get(), aff, off, b, H, W);
    RowCorners<A>& cr = st.corners;
    std::unique_ptr<A[]> g_num(new A[W]), g_sum(new A[W]), sum_w(new A[W]), grad_di(new A[W]),
        grad_ci(new A[W]), values(new A[8 * W]);
    for (int64_t y = y_begin; y < y_end; ++y) {
      st.sums(y);
      const A* __restrict__ go = grad_out + b * HW + y * W;
      const A* __restrict__ dp = st.d + y * W;
      for (int64_t x = 0; x < W; ++x) {
        const A norm = clamp_min(st.sum[x], floor);
        g_num[x] = go[x] / norm;
        g_sum[x] = st.sum[x] >= floor ? -go[x] * st.num[x] / (norm * norm) : A(0);  // clamp_min's gradient
        sum_w[x] = A(0);
      }
      for (int i = 0; i < kNeighbours; ++i) {
        st.neighbour(y, i);
        const int64_t plane = (b * kNeighbours + i) * HW + y * W;
        A* goy = grad_off + (b * kNeighbours + i) * 2 * HW + y * W;
        A* gox = goy + HW;
        gather_corners(st.dmap, st.cmap, cr, values.get(), W);
        neighbour_gradients(values.get(), cr.weight[0].get(), cr.weight[1].get(), cr.weight[2].get(),
                            cr.weight[3].get(), cr.fy.get(), cr.fx.get(), cr.grad_y, cr.grad_x, aff + plane, dp,
                            g_num.get(), g_sum.get(), sum_w.get(), grad_aff + plane, goy, gox, grad_di.get(),
                            grad_ci.get(), W);
        for (int64_t x = 0; x < W; ++x)  // the scatter: scalar, corners of different pixels may coincide
          for (int j = 0; j < 4; ++j) {
            const int32_t idx = cr.index[j][x];
            if (idx < 0) continue;
            const A w = cr.weight[j][x];
            dst[2 * int64_t(idx)] += w * grad_di[x];
            dst[2 * int64_t(idx) + 1] += w * grad_ci[x];
          }
      }
      A* __restrict__ gd = grad_d + b * HW + y * W;
      for (int64_t x = 0; x < W; ++x) gd[x] = go[x] - g_num[x] * sum_w[x];  // d's own term; sampled part below
    }
  });
  at::parallel_for(0, B * HW, 16384, [&](int64_t begin, int64_t end) {
    for (int64_t q = begin; q < end; ++q) grad_d[q] += grad_maps[2 * q];
  });
}

void check_propagate_inputs(const at::Tensor& d, const at::Tensor& conf, const at::Tensor& aff,
                            const at::Tensor& off) {
  TORCH_CHECK(d.dim() == 4 && d.size(1) == 1, "propagate: disparity must be (B, 1, H, W)");
  const auto dtype = d.scalar_type();
  TORCH_CHECK(dtype == at::kFloat || dtype == at::kDouble, "propagate: float32 or float64 inputs, got ", dtype);
  const int64_t B = d.size(0), H = d.size(2), W = d.size(3);
  check_plane_size(H, W, "propagate");
  check_input(d, "propagate: disparity", dtype, {B, 1, H, W});
  check_input(conf, "propagate: confidence", dtype, {B, 1, H, W});
  check_input(aff, "propagate: affinity", dtype, {B, kNeighbours, H, W});
  check_input(off, "propagate: offsets", dtype, {B, kNeighbours, 2, H, W});
}

}  // namespace

// disparity, confidence (B, 1, H, W); affinity (B, 8, H, W); offsets (B, 8, 2, H, W) → (B, 1, H, W).
at::Tensor propagate(const at::Tensor& d, const at::Tensor& conf, const at::Tensor& aff, const at::Tensor& off,
                     double floor) {
  check_propagate_inputs(d, conf, aff, off);
  at::Tensor out = at::empty_like(d);
  AT_DISPATCH_FLOATING_TYPES(d.scalar_type(), "propagate", [&] {
    propagate_kernel<scalar_t>(d.data_ptr<scalar_t>(), conf.data_ptr<scalar_t>(), aff.data_ptr<scalar_t>(),
                               off.data_ptr<scalar_t>(), out.data_ptr<scalar_t>(), d.size(0), d.size(2),
                               d.size(3), static_cast<scalar_t>(floor));
  });
  return out;
}

// Gradients of propagate: (grad_disparity, grad_confidence, grad_affinity, grad_offsets).
std::vector<at::Tensor> propagate_backward(const at::Tensor& grad_out, const at::Tensor& d, const at::Tensor& conf,
                                           const at::Tensor& aff, const at::Tensor& off, double floor) {
  check_propagate_inputs(d, conf, aff, off);
  check_input(grad_out, "propagate_backward: grad", d.scalar_type(), d.sizes());
  const int64_t B = d.size(0), H = d.size(2), W = d.size(3);
  at::Tensor grad_d = at::empty_like(d), grad_maps = at::empty({B, H * W, 2}, d.options()),
             grad_aff = at::empty_like(aff), grad_off = at::empty_like(off);
  AT_DISPATCH_FLOATING_TYPES(d.scalar_type(), "propagate_backward", [&] {
    propagate_backward_kernel<scalar_t>(
        grad_out.data_ptr<scalar_t>(), d.data_ptr<scalar_t>(), conf.data_ptr<scalar_t>(),
        aff.data_ptr<scalar_t>(), off.data_ptr<scalar_t>(), grad_d.data_ptr<scalar_t>(),
        grad_maps.data_ptr<scalar_t>(), grad_aff.data_ptr<scalar_t>(), grad_off.data_ptr<scalar_t>(), B, H, W,
        static_cast<scalar_t>(floor));
  });
  at::Tensor grad_c = grad_maps.select(2, 1).reshape({B, 1, H, W});
  return {grad_d, grad_c, grad_aff, grad_off};
}

}  // namespace ninet_kernels
