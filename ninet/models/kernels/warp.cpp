// The right-to-left warp: out[b, c, y, x] = right[b, c, y, x − d(b, y, x)], bilinear along x, border padding.
// Follows grid_sample(bilinear, padding_mode="border", align_corners=True) with the row exact, and
// ninet's normalise_grid: a NaN position reads the last column, and a clipped position has no gradient.
#include "common.h"

#include <ATen/ops/empty.h>
#include <ATen/ops/empty_like.h>
#include <ATen/ops/zeros.h>

namespace ninet_kernels {
namespace {

template <typename in_t>
void warp_kernel(const in_t* right, const acc_type<in_t>* disp, acc_type<in_t>* out, int64_t B, int64_t C,
                 int64_t H, int64_t W, const int64_t* st) {
  using A = acc_type<in_t>;
  at::parallel_for(0, B * H, row_grain(W * C), [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / H, y = row % H;
      const A* d = disp + row * W;
      for (int64_t x = 0; x < W; ++x) {
        const Column<A> col = border_column<A>(A(x) - d[x], W);
        for (int64_t c = 0; c < C; ++c) {
          const in_t* r = right + b * st[0] + c * st[1] + y * st[2];
          const A r1 = col.has_x1 ? A(r[(col.x0 + 1) * st[3]]) : A(0);
          out[((b * C + c) * H + y) * W + x] = (A(1) - col.fx) * A(r[col.x0 * st[3]]) + col.fx * r1;
        }
      }
    }
  });
}

// Rows are independent (the row is exact), so each row's task scatters into its own row of grad_right.
template <typename in_t>
void warp_backward_kernel(const acc_type<in_t>* grad_out, const in_t* right, const acc_type<in_t>* disp,
                          acc_type<in_t>* grad_right, acc_type<in_t>* grad_disp, int64_t B, int64_t C, int64_t H,
                          int64_t W, const int64_t* st) {
  using A = acc_type<in_t>;
  at::parallel_for(0, B * H, row_grain(W * C), [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / H, y = row % H;
      const A* d = disp + row * W;
      for (int64_t x = 0; x < W; ++x) {
        const Column<A> col = border_column<A>(A(x) - d[x], W);
        A g_pos = A(0);
        for (int64_t c = 0; c < C; ++c) {
          const int64_t o = ((b * C + c) * H + y) * W;
          const in_t* r = right + b * st[0] + c * st[1] + y * st[2];
          const A go = grad_out[o + x];
          const A r0 = A(r[col.x0 * st[3]]), r1 = col.has_x1 ? A(r[(col.x0 + 1) * st[3]]) : A(0);
          g_pos += go * (r1 - r0);
          grad_right[o + col.x0] += (A(1) - col.fx) * go;
          if (col.has_x1) grad_right[o + col.x0 + 1] += col.fx * go;
        }
        grad_disp[row * W + x] = col.grad ? -g_pos : A(0);  // position x − d
      }
    }
  });
}

void check_warp_inputs(const at::Tensor& right, const at::Tensor& disp) {
  TORCH_CHECK(right.dim() == 4 && right.device().is_cpu(), "warp: right must be a CPU (B, C, H, W) tensor");
  const auto dtype = right.scalar_type();
  TORCH_CHECK(dtype == at::kFloat || dtype == at::kDouble || dtype == at::kBFloat16,
              "warp: float32, bfloat16 or float64 right, got ", dtype);
  check_input(disp, "warp: disparity", acc_scalar_type(dtype), {right.size(0), 1, right.size(2), right.size(3)});
}

}  // namespace

// right (B, C, H, W) any strides, disparity (B, 1, H, W) → (B, C, H, W) contiguous, accumulation dtype.
at::Tensor warp(const at::Tensor& right, const at::Tensor& disp) {
  check_warp_inputs(right, disp);
  const int64_t B = right.size(0), C = right.size(1), H = right.size(2), W = right.size(3);
  at::Tensor out = at::empty({B, C, H, W}, disp.options());
  const int64_t strides[4] = {right.stride(0), right.stride(1), right.stride(2), right.stride(3)};
  dispatch_in_out(right.scalar_type(), right.scalar_type(), "warp", [&](auto in_tag, auto) {
    using in_t = decltype(in_tag);
    using A = acc_type<in_t>;
    warp_kernel<in_t>(right.data_ptr<in_t>(), disp.data_ptr<A>(), out.data_ptr<A>(), B, C, H, W, strides);
  });
  return out;
}

// Gradients of warp: (grad_right (B, C, H, W), grad_disparity (B, 1, H, W)), accumulation dtype.
std::vector<at::Tensor> warp_backward(const at::Tensor& grad_out, const at::Tensor& right, const at::Tensor& disp) {
  check_warp_inputs(right, disp);
  const int64_t B = right.size(0), C = right.size(1), H = right.size(2), W = right.size(3);
  check_input(grad_out, "warp_backward: grad", disp.scalar_type(), {B, C, H, W});
  at::Tensor grad_right = at::zeros({B, C, H, W}, disp.options()), grad_disp = at::empty_like(disp);
  const int64_t strides[4] = {right.stride(0), right.stride(1), right.stride(2), right.stride(3)};
  dispatch_in_out(right.scalar_type(), right.scalar_type(), "warp_backward", [&](auto in_tag, auto) {
    using in_t = decltype(in_tag);
    using A = acc_type<in_t>;
    warp_backward_kernel<in_t>(grad_out.data_ptr<A>(), right.data_ptr<in_t>(), disp.data_ptr<A>(),
                               grad_right.data_ptr<A>(), grad_disp.data_ptr<A>(), B, C, H, W, strides);
  });
  return {grad_right, grad_disp};
}

}  // namespace ninet_kernels
