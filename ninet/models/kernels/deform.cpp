// Modulated deformable convolution (DCNv2) columns: bilinear sampling of K taps fused with the mask.
//
// columns[b, p, k, c] = m_k(p) * x(p + p_k + Δp_k(p))[c], written once in the dtype of the GEMM that
// follows, k-major so that the inner loop runs over contiguous channels of a channels-last input.
// Sampling follows grid_sample(bilinear, padding_mode="zeros", align_corners=True) in pixel coordinates.
#include "common.h"

#include <ATen/ops/empty.h>
#include <ATen/ops/empty_like.h>

#include <vector>

namespace ninet_kernels {
namespace {

struct Taps {
  std::vector<int64_t> dy, dx;  // the fixed offset p_k of each tap, row-major, centred
  Taps(int64_t kh, int64_t kw, int64_t dilation) {
    for (int64_t i = 0; i < kh; ++i)
      for (int64_t j = 0; j < kw; ++j) {
        dy.push_back((i - kh / 2) * dilation);
        dx.push_back((j - kw / 2) * dilation);
      }
  }
};

// The corners of every tap for one output row: taps[k] holds row y's positions p + p_k + Δp_k.
template <typename A>
struct TapCorners {
  std::vector<RowCorners<A>> taps;
  TapCorners(int64_t K, int64_t W) {
    taps.reserve(K);
    for (int64_t k = 0; k < K; ++k) taps.emplace_back(W);
  }
  void compute(const A* offset, int64_t b, int64_t y, int64_t H, int64_t W, const Taps& t) {
    const int64_t K = static_cast<int64_t>(taps.size()), HW = H * W;
    for (int64_t k = 0; k < K; ++k) {
      const A* oy = offset + (b * K + k) * 2 * HW + y * W;
      taps[k].compute(A(y + t.dy[k]), oy, A(t.dx[k]), oy + HW, H, W);
    }
  }
};

template <typename in_t, typename out_t>
void columns_kernel(const in_t* x, const acc_type<in_t>* offset, const acc_type<in_t>* mask, out_t* columns,
                    int64_t B, int64_t C, int64_t H, int64_t W, const Taps& taps) {
  using A = acc_type<in_t>;
  const int64_t K = static_cast<int64_t>(taps.dy.size()), HW = H * W;
  const std::vector<in_t> zeros(C, in_t(0));  // the row an outside corner reads
  at::parallel_for(0, B * H, row_grain(W * K * C), [&](int64_t begin, int64_t end) {
    TapCorners<A> corners(K, W);
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / H, y = row % H;
      const in_t* xb = x + b * HW * C;
      corners.compute(offset, b, y, H, W, taps);
      for (int64_t xw = 0; xw < W; ++xw) {
        const int64_t p = y * W + xw;
        out_t* out = columns + (b * HW + p) * K * C;
        for (int64_t k = 0; k < K; ++k, out += C) {
          const RowCorners<A>& cr = corners.taps[k];
          const A m = mask[(b * K + k) * HW + p];
          const in_t* v[4];
          A wm[4];  // the bilinear weights times the mask
          for (int j = 0; j < 4; ++j) {
            const int32_t i = cr.index[j][xw];
            v[j] = i >= 0 ? xb + int64_t(i) * C : zeros.data();
            wm[j] = cr.weight[j][xw];
          }
          const in_t* __restrict__ v0 = v[0];
          const in_t* __restrict__ v1 = v[1];
          const in_t* __restrict__ v2 = v[2];
          const in_t* __restrict__ v3 = v[3];
          out_t* __restrict__ o = out;
          for (int64_t c = 0; c < C; ++c)
            o[c] = static_cast<out_t>(m * (wm[0] * A(v0[c]) + wm[1] * A(v1[c]) + wm[2] * A(v2[c]) + wm[3] * A(v3[c])));
        }
      }
    }
  });
}

template <typename in_t, typename out_t>
void columns_backward_kernel(const out_t* grad_columns, const in_t* x, const acc_type<in_t>* offset,
                             const acc_type<in_t>* mask, acc_type<in_t>* grad_x, acc_type<in_t>* grad_offset,
                             acc_type<in_t>* grad_mask, int64_t B, int64_t C, int64_t H, int64_t W,
                             const Taps& taps) {
  using A = acc_type<in_t>;
  const int64_t K = static_cast<int64_t>(taps.dy.size()), HW = H * W;
  const std::vector<in_t> zeros(C, in_t(0));
  parallel_scatter<A>(B, H, HW * C, W * K * C, grad_x, [&](int64_t b, int64_t y_begin, int64_t y_end, A* dst) {
    const in_t* xb = x + b * HW * C;
    TapCorners<A> corners(K, W);
    for (int64_t y = y_begin; y < y_end; ++y) {
      corners.compute(offset, b, y, H, W, taps);
      for (int64_t xw = 0; xw < W; ++xw) {
        const int64_t p = y * W + xw;
        const out_t* g_tap = grad_columns + (b * HW + p) * K * C;
        for (int64_t k = 0; k < K; ++k, g_tap += C) {
          const RowCorners<A>& cr = corners.taps[k];
          const int64_t plane = (b * K + k) * HW + p, oy = (b * K + k) * 2 * HW + p, ox = oy + HW;
          const A m = mask[plane];
          const in_t* v[4];
          for (int j = 0; j < 4; ++j) {
            const int32_t i = cr.index[j][xw];
            v[j] = i >= 0 ? xb + int64_t(i) * C : zeros.data();
          }
          const in_t* __restrict__ v0 = v[0];
          const in_t* __restrict__ v1 = v[1];
          const in_t* __restrict__ v2 = v[2];
          const in_t* __restrict__ v3 = v[3];
          const out_t* __restrict__ g = g_tap;
          const A w0 = cr.weight[0][xw], w1 = cr.weight[1][xw], w2 = cr.weight[2][xw], w3 = cr.weight[3][xw];
          const A fy = cr.fy[xw], fx = cr.fx[xw];
          A g_mask = A(0), g_fy = A(0), g_fx = A(0);
          for (int64_t c = 0; c < C; ++c) {
            const A gc = A(g[c]), a0 = A(v0[c]), a1 = A(v1[c]), a2 = A(v2[c]), a3 = A(v3[c]);
            g_mask += gc * (w0 * a0 + w1 * a1 + w2 * a2 + w3 * a3);
            g_fy += gc * ((A(1) - fx) * (a2 - a0) + fx * (a3 - a1));
            g_fx += gc * ((A(1) - fy) * (a1 - a0) + fy * (a3 - a2));
          }
          grad_mask[plane] = g_mask;
          grad_offset[oy] = cr.grad_y ? m * g_fy : A(0);
          grad_offset[ox] = cr.grad_x ? m * g_fx : A(0);
          for (int j = 0; j < 4; ++j) {
            const int32_t i = cr.index[j][xw];
            if (i < 0) continue;
            A* __restrict__ d = dst + int64_t(i) * C;
            const A s = m * cr.weight[j][xw];
            for (int64_t c = 0; c < C; ++c) d[c] += s * A(g[c]);
          }
        }
      }
    }
  });
}

void check_sampling_inputs(const at::Tensor& x, const at::Tensor& offset, const at::Tensor& mask, int64_t K) {
  TORCH_CHECK(x.dim() == 4 && x.is_contiguous() && x.device().is_cpu(),
              "deform_columns: x must be a contiguous CPU (B, H, W, C) tensor");
  const int64_t B = x.size(0), H = x.size(1), W = x.size(2);
  check_plane_size(H, W, "deform_columns");
  const auto acc = acc_scalar_type(x.scalar_type());
  check_input(offset, "deform_columns: offset", acc, {B, 2 * K, H, W});
  check_input(mask, "deform_columns: mask", acc, {B, K, H, W});
}

}  // namespace

// x (B, H, W, C) channels-last, offset (B, 2K, H, W) (Δy, Δx) per tap, mask (B, K, H, W) → (B, H*W, K*C).
at::Tensor deform_columns(const at::Tensor& x, const at::Tensor& offset, const at::Tensor& mask, int64_t kh,
                          int64_t kw, int64_t dilation, at::ScalarType out_dtype) {
  const Taps taps(kh, kw, dilation);
  const int64_t K = kh * kw;
  check_sampling_inputs(x, offset, mask, K);
  const int64_t B = x.size(0), H = x.size(1), W = x.size(2), C = x.size(3);
  at::Tensor columns = at::empty({B, H * W, K * C}, x.options().dtype(out_dtype));
  dispatch_in_out(x.scalar_type(), out_dtype, "deform_columns", [&](auto in_tag, auto out_tag) {
    using in_t = decltype(in_tag);
    using out_t = decltype(out_tag);
    using A = acc_type<in_t>;
    columns_kernel<in_t, out_t>(x.data_ptr<in_t>(), offset.data_ptr<A>(), mask.data_ptr<A>(),
                                columns.data_ptr<out_t>(), B, C, H, W, taps);
  });
  return columns;
}

// Gradients of deform_columns: (grad_x (B, H, W, C), grad_offset (B, 2K, H, W), grad_mask (B, K, H, W)),
// in the accumulation dtype (float32, or float64 for double inputs).
std::vector<at::Tensor> deform_columns_backward(const at::Tensor& grad_columns, const at::Tensor& x,
                                                const at::Tensor& offset, const at::Tensor& mask, int64_t kh,
                                                int64_t kw, int64_t dilation) {
  const Taps taps(kh, kw, dilation);
  const int64_t K = kh * kw;
  check_sampling_inputs(x, offset, mask, K);
  const int64_t B = x.size(0), H = x.size(1), W = x.size(2), C = x.size(3);
  TORCH_CHECK(grad_columns.is_contiguous() && grad_columns.sizes() == at::IntArrayRef({B, H * W, K * C}),
              "deform_columns_backward: grad_columns must be a contiguous (B, H*W, K*C) tensor");
  const auto acc = offset.options();
  at::Tensor grad_x = at::empty({B, H, W, C}, acc), grad_offset = at::empty_like(offset),
             grad_mask = at::empty_like(mask);
  dispatch_in_out(x.scalar_type(), grad_columns.scalar_type(), "deform_columns_backward",
                  [&](auto in_tag, auto out_tag) {
                    using in_t = decltype(in_tag);
                    using out_t = decltype(out_tag);
                    using A = acc_type<in_t>;
                    columns_backward_kernel<in_t, out_t>(
                        grad_columns.data_ptr<out_t>(), x.data_ptr<in_t>(), offset.data_ptr<A>(),
                        mask.data_ptr<A>(), grad_x.data_ptr<A>(), grad_offset.data_ptr<A>(),
                        grad_mask.data_ptr<A>(), B, C, H, W, taps);
                  });
  return {grad_x, grad_offset, grad_mask};
}

}  // namespace ninet_kernels
