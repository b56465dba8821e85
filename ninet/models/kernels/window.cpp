// The local cost window in one pass: out[b, j, y, x] = Σ_c left[b, c, y, x] · right[b, c, y, x − d(b, y, x) − k],
// k = j − r, the right features sampled as the warp samples them (bilinear along x, border padding).
// ninet.models.local_cost.unit_correlation materialises the K warped copies of the right features and
// multiplies them with the left; here each row computes its K columns once and accumulates the dot products
// channel by channel, reading both rows contiguously. The disparity is not differentiated (the window is
// read at the estimate), so the backward gives the features' gradients only.
#include "common.h"

#include <ATen/Dispatch.h>
#include <ATen/ops/empty.h>
#include <ATen/ops/zeros_like.h>

#include <vector>

namespace ninet_kernels {
namespace {

// The K border columns of one row: column (j, x) samples x − (d(x) + k), k = j − r, as the warp does
// (the shifted disparity d + k first, in the accumulation type, as unit_correlation forms it).
// Fills ``cols`` (K * W entries, one buffer per parallel task).
template <typename A>
void row_columns(const A* d, int64_t W, int64_t radius, std::vector<Column<A>>& cols) {
  const int64_t K = 2 * radius + 1;
  for (int64_t j = 0; j < K; ++j) {
    const A k = A(j - radius);
    for (int64_t x = 0; x < W; ++x) cols[j * W + x] = border_column<A>(A(x) - (d[x] + k), W);
  }
}

// Calls ``body(b, y, cols)`` for every row (b, y) of the B×H rows in parallel, ``cols`` that row's K×W
// border columns (one buffer per task).
template <typename A, typename F>
void for_each_row(const A* disp, int64_t B, int64_t C, int64_t H, int64_t W, int64_t radius, F&& body) {
  const int64_t K = 2 * radius + 1;
  at::parallel_for(0, B * H, row_grain(W * C * K), [&](int64_t begin, int64_t end) {
    std::vector<Column<A>> cols(K * W);
    for (int64_t row = begin; row < end; ++row) {
      row_columns<A>(disp + row * W, W, radius, cols);
      body(row / H, row % H, cols);
    }
  });
}

template <typename A>
void window_kernel(const A* left, const A* right, const A* disp, A* out, int64_t B, int64_t C, int64_t H, int64_t W,
                   int64_t radius) {
  const int64_t K = 2 * radius + 1;
  for_each_row<A>(disp, B, C, H, W, radius, [&](int64_t b, int64_t y, const std::vector<Column<A>>& cols) {
    A* o = out + (b * K * H + y) * W;  // channel j of this row at o + j * H * W
    for (int64_t j = 0; j < K; ++j) std::fill(o + j * H * W, o + j * H * W + W, A(0));
    for (int64_t c = 0; c < C; ++c) {
      const A* l = left + ((b * C + c) * H + y) * W;
      const A* r = right + ((b * C + c) * H + y) * W;
      for (int64_t j = 0; j < K; ++j) {
        const Column<A>* col = cols.data() + j * W;
        A* oj = o + j * H * W;
        for (int64_t x = 0; x < W; ++x) {
          const A r1 = col[x].has_x1 ? r[col[x].x0 + 1] : A(0);
          oj[x] += l[x] * ((A(1) - col[x].fx) * r[col[x].x0] + col[x].fx * r1);
        }
      }
    }
  });
}

// Rows are independent (a column stays in its row), so each task scatters into its own rows of grad_right.
template <typename A>
void window_backward_kernel(const A* grad_out, const A* left, const A* right, const A* disp, A* grad_left,
                            A* grad_right, int64_t B, int64_t C, int64_t H, int64_t W, int64_t radius) {
  const int64_t K = 2 * radius + 1;
  for_each_row<A>(disp, B, C, H, W, radius, [&](int64_t b, int64_t y, const std::vector<Column<A>>& cols) {
    const A* g = grad_out + (b * K * H + y) * W;
    for (int64_t c = 0; c < C; ++c) {
      const int64_t offset = ((b * C + c) * H + y) * W;
      const A* l = left + offset;
      const A* r = right + offset;
      A* gl = grad_left + offset;
      A* gr = grad_right + offset;
      for (int64_t j = 0; j < K; ++j) {
        const Column<A>* col = cols.data() + j * W;
        const A* gj = g + j * H * W;
        for (int64_t x = 0; x < W; ++x) {
          const A r1 = col[x].has_x1 ? r[col[x].x0 + 1] : A(0);
          gl[x] += gj[x] * ((A(1) - col[x].fx) * r[col[x].x0] + col[x].fx * r1);
          const A gx = gj[x] * l[x];
          gr[col[x].x0] += (A(1) - col[x].fx) * gx;
          if (col[x].has_x1) gr[col[x].x0 + 1] += col[x].fx * gx;
        }
      }
    }
  });
}

void check_window_inputs(const at::Tensor& left, const at::Tensor& right, const at::Tensor& disp) {
  TORCH_CHECK(left.dim() == 4, "window: left must be (B, C, H, W)");
  const auto dtype = left.scalar_type();
  TORCH_CHECK(dtype == at::kFloat || dtype == at::kDouble, "window: float32 or float64 features, got ", dtype);
  check_input(left, "window: left", dtype, left.sizes());
  check_input(right, "window: right", dtype, left.sizes());
  check_input(disp, "window: disparity", dtype, {left.size(0), 1, left.size(2), left.size(3)});
}

}  // namespace

// left, right (B, C, H, W), disparity (B, 1, H, W), all contiguous, one dtype → (B, 2r + 1, H, W).
at::Tensor window(const at::Tensor& left, const at::Tensor& right, const at::Tensor& disp, int64_t radius) {
  check_window_inputs(left, right, disp);
  TORCH_CHECK(radius >= 0, "window: radius must be at least 0");
  const int64_t B = left.size(0), C = left.size(1), H = left.size(2), W = left.size(3);
  at::Tensor out = at::empty({B, 2 * radius + 1, H, W}, left.options());
  AT_DISPATCH_FLOATING_TYPES(left.scalar_type(), "window", [&] {
    window_kernel<scalar_t>(left.data_ptr<scalar_t>(), right.data_ptr<scalar_t>(), disp.data_ptr<scalar_t>(),
                            out.data_ptr<scalar_t>(), B, C, H, W, radius);
  });
  return out;
}

// Gradients of window: (grad_left, grad_right), each (B, C, H, W); the disparity gets none.
std::vector<at::Tensor> window_backward(const at::Tensor& grad_out, const at::Tensor& left, const at::Tensor& right,
                                        const at::Tensor& disp, int64_t radius) {
  check_window_inputs(left, right, disp);
  const int64_t B = left.size(0), C = left.size(1), H = left.size(2), W = left.size(3);
  check_input(grad_out, "window_backward: grad", left.scalar_type(), {B, 2 * radius + 1, H, W});
  at::Tensor grad_left = at::zeros_like(left), grad_right = at::zeros_like(right);
  AT_DISPATCH_FLOATING_TYPES(left.scalar_type(), "window_backward", [&] {
    window_backward_kernel<scalar_t>(grad_out.data_ptr<scalar_t>(), left.data_ptr<scalar_t>(),
                                     right.data_ptr<scalar_t>(), disp.data_ptr<scalar_t>(),
                                     grad_left.data_ptr<scalar_t>(), grad_right.data_ptr<scalar_t>(), B, C, H, W,
                                     radius);
  });
  return {grad_left, grad_right};
}

}  // namespace ninet_kernels
