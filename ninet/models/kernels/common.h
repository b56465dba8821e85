// Shared pieces of the fused sampling kernels: accumulation types, grid_sample's bilinear corners
// (zeros padding, align_corners=True, in pixel coordinates) and a race-free parallel scatter.
#pragma once

#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <c10/util/BFloat16.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <memory>

namespace ninet_kernels {

// Rows per parallel task such that a task does at least ~32 k inner-loop steps: small maps (the coarse
// scales, gradcheck's tiny inputs) run on one thread instead of paying OpenMP's fork and join.
inline int64_t row_grain(int64_t work_per_row) {
  constexpr int64_t kTaskWork = 32768;
  return std::max<int64_t>(1, kTaskWork / std::max<int64_t>(1, work_per_row));
}

// fp32 accumulation for float and bfloat16 inputs, fp64 for double (gradcheck)
template <typename T> struct Accumulate { using type = float; };
template <> struct Accumulate<double> { using type = double; };
template <typename T> using acc_type = typename Accumulate<T>::type;

// The four bilinear corners of the positions of one output row, computed for the whole row in one
// vectorisable loop: position x is (y_base + oy[x], x_base + x + ox[x]) pixels in an H x W map.
// Corner j (0: y0 x0, 1: y0 x1, 2: y1 x0, 3: y1 x1) has the element index y * W + x, or -1 outside the
// image, where its weight is 0: it reads 0 and receives no gradient, exactly as
// grid_sample(padding_mode="zeros", align_corners=True) skips it. NaN positions and positions beyond one
// pixel outside the image have four outside corners (ninet's normalise_grid sends NaN outside).
// fy, fx are the fractional parts (for gradients); on a size-1 axis grid_sample maps every coordinate
// to 0, so the position is 0 there and has no gradient (grad_y, grad_x false).
template <typename A>
struct RowCorners {
  std::unique_ptr<int32_t[]> index[4];
  std::unique_ptr<A[]> weight[4];
  std::unique_ptr<A[]> fy, fx;
  std::unique_ptr<A[]> zeros;  // the offsets of a size-1 axis
  bool grad_y = true, grad_x = true;

  explicit RowCorners(int64_t W) : fy(new A[W]), fx(new A[W]), zeros(new A[W]()) {
    for (int j = 0; j < 4; ++j) {
      index[j].reset(new int32_t[W]);
      weight[j].reset(new A[W]);
    }
  }

  void compute(A y_base, const A* oy, A x_base, const A* ox, int64_t H, int64_t W) {
    grad_y = H > 1;
    grad_x = W > 1;
    if (!grad_y) {  // every position on a size-1 axis is 0, whatever the offset (NaN included)
      y_base = A(0);
      oy = zeros.get();
    }
    if (!grad_x) {
      x_base = A(0);
      ox = zeros.get();
    }
    row_corners(y_base, oy, x_base, ox, static_cast<int32_t>(H), static_cast<int32_t>(W), index[0].get(),
                index[1].get(), index[2].get(), index[3].get(), weight[0].get(), weight[1].get(), weight[2].get(),
                weight[3].get(), fy.get(), fx.get());
  }

  // The loop of compute. GCC vectorises it only as a free function with restrict pointers and without
  // bool selects between int and float values: validity is an int 0/1 that multiplies.
  static void row_corners(A y_base, const A* __restrict__ oy, A x_base, const A* __restrict__ ox, int32_t h,
                          int32_t w, int32_t* __restrict__ i0, int32_t* __restrict__ i1, int32_t* __restrict__ i2,
                          int32_t* __restrict__ i3, A* __restrict__ w0, A* __restrict__ w1, A* __restrict__ w2,
                          A* __restrict__ w3, A* __restrict__ fy_out, A* __restrict__ fx_out) {
    for (int32_t x = 0; x < w; ++x) {
      A py = y_base + oy[x];
      A px = (x_base + A(x)) + ox[x];
      const bool near = (py > A(-2)) & (py < A(h + 1)) & (px > A(-2)) & (px < A(w + 1));  // false for NaN
      py = near ? py : A(-2);
      px = near ? px : A(-2);
      const A y0f = std::floor(py), x0f = std::floor(px);
      const int32_t y0 = static_cast<int32_t>(y0f), x0 = static_cast<int32_t>(x0f);
      const A fy_ = py - y0f, fx_ = px - x0f;
      const int32_t vy0 = (y0 >= 0) & (y0 < h), vy1 = (y0 >= -1) & (y0 < h - 1);
      const int32_t vx0 = (x0 >= 0) & (x0 < w), vx1 = (x0 >= -1) & (x0 < w - 1);
      const int32_t r0 = y0 * w + x0;
      i0[x] = (r0 + 1) * (vy0 & vx0) - 1;  // r0 inside, -1 outside
      i1[x] = (r0 + 2) * (vy0 & vx1) - 1;
      i2[x] = (r0 + w + 1) * (vy1 & vx0) - 1;
      i3[x] = (r0 + w + 2) * (vy1 & vx1) - 1;
      const A wy0 = (A(1) - fy_) * A(vy0), wy1 = fy_ * A(vy1), wx0 = (A(1) - fx_) * A(vx0), wx1 = fx_ * A(vx1);
      w0[x] = wy0 * wx0;
      w1[x] = wy0 * wx1;
      w2[x] = wy1 * wx0;
      w3[x] = wy1 * wx1;
      fy_out[x] = fy_;
      fx_out[x] = fx_;
    }
  }
};

// Copies of B maps of `plane` elements, each with a zero before it: with map = result + b * (plane + 1) + 1,
// map[-1] is 0, so an outside corner (index -1) reads 0 with a plain (gatherable) load and never multiplies
// a NaN or inf of the map by its zero weight.
template <typename A>
std::unique_ptr<A[]> zero_prefixed(const A* src, int64_t B, int64_t plane) {
  std::unique_ptr<A[]> out(new A[B * (plane + 1)]);
  at::parallel_for(0, B, row_grain(plane), [&](int64_t begin, int64_t end) {
    for (int64_t b = begin; b < end; ++b) {
      out[b * (plane + 1)] = A(0);
      std::memcpy(out.get() + b * (plane + 1) + 1, src + b * plane, sizeof(A) * plane);
    }
  });
  return out;
}

// Planes of up to 2^31 elements: corner indices are int32 (twice the SIMD lanes of int64 gathers).
inline void check_plane_size(int64_t H, int64_t W, const char* name) {
  TORCH_CHECK(H * W < (int64_t(1) << 31) - 2 * W, name, ": a map of ", H, " x ", W, " pixels is too large");
}

// Runs body(b, row_begin, row_end, dst) for every batch item b over row slabs in parallel. Each task
// scatters into its own zeroed plane dst of `plane` elements (the gradient of one batch item), so tasks
// never write the same memory; slab 0 writes straight into out + b * plane, the other slabs' planes are
// summed into it afterwards. With B >= threads there is one slab per item and no extra memory.
// work_per_row sizes the tasks as row_grain does: a small map is one slab per item, all on one thread.
template <typename A, typename F>
void parallel_scatter(int64_t B, int64_t H, int64_t plane, int64_t work_per_row, A* out, const F& body) {
  const int64_t threads = at::get_num_threads(), grain = row_grain(work_per_row);
  const int64_t wanted = std::min<int64_t>(threads, (B * H + grain - 1) / grain);  // tasks worth a thread
  const int64_t slabs = std::max<int64_t>(1, std::min<int64_t>(H, (wanted + B - 1) / B));
  std::unique_ptr<A[]> scratch(slabs > 1 ? new A[B * (slabs - 1) * plane] : nullptr);
  auto plane_of = [&](int64_t b, int64_t s) {
    return s == 0 ? out + b * plane : scratch.get() + (b * (slabs - 1) + s - 1) * plane;
  };
  at::parallel_for(0, B * slabs, std::max<int64_t>(1, (B * slabs + wanted - 1) / std::max<int64_t>(1, wanted)),
                   [&](int64_t begin, int64_t end) {
    for (int64_t t = begin; t < end; ++t) {
      const int64_t b = t / slabs, s = t % slabs;
      A* dst = plane_of(b, s);
      std::memset(dst, 0, sizeof(A) * plane);
      body(b, H * s / slabs, H * (s + 1) / slabs, dst);
    }
  });
  if (slabs == 1) return;
  at::parallel_for(0, B * plane, 16384, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const int64_t b = i / plane, j = i % plane;
      A sum = A(0);
      for (int64_t s = 1; s < slabs; ++s) sum += plane_of(b, s)[j];
      out[i] += sum;
    }
  });
}

// Calls f(in_t{}, out_t{}) for the (input, output) dtype pairs the kernels are built for: float and
// bfloat16 in any combination (the model's fp32 and bf16-autocast paths) and double (gradcheck).
template <typename F>
void dispatch_in_out(at::ScalarType in, at::ScalarType out, const char* name, F&& f) {
  using at::kBFloat16, at::kDouble, at::kFloat;
  using bf16 = c10::BFloat16;
  if (in == kFloat && out == kFloat) f(float{}, float{});
  else if (in == kBFloat16 && out == kBFloat16) f(bf16{}, bf16{});
  else if (in == kFloat && out == kBFloat16) f(float{}, bf16{});
  else if (in == kBFloat16 && out == kFloat) f(bf16{}, float{});
  else if (in == kDouble && out == kDouble) f(double{}, double{});
  else TORCH_CHECK(false, name, ": unsupported dtypes ", in, " -> ", out);
}

// The accumulation dtype of an input dtype: double for double, float otherwise.
inline at::ScalarType acc_scalar_type(at::ScalarType t) { return t == at::kDouble ? at::kDouble : at::kFloat; }

// Checks a tensor the kernels read with raw pointers: CPU, contiguous, the expected dtype and shape.
inline void check_input(const at::Tensor& t, const char* name, at::ScalarType dtype, at::IntArrayRef sizes) {
  TORCH_CHECK(t.device().is_cpu(), name, " must be a CPU tensor");
  TORCH_CHECK(t.scalar_type() == dtype, name, " must be ", dtype, ", got ", t.scalar_type());
  TORCH_CHECK(t.sizes() == sizes, name, " must have shape ", sizes, ", got ", t.sizes());
  TORCH_CHECK(t.is_contiguous(), name, " must be contiguous");
}

// Border padding along a row (the warp and the cost window): column x0 and weight fx of x1 = x0 + 1 (x1 == W
// reads 0); grad = whether the position moves with d. As grid_sample(border, align_corners=True) with
// ninet's normalise_grid: a NaN position reads the last column, a clipped one has no gradient.
template <typename A>
struct Column {
  int64_t x0;
  A fx;
  bool has_x1, grad;
};

template <typename A>
inline Column<A> border_column(A pos, int64_t W) {
  bool grad = true;
  if (W == 1) {  // grid_sample maps every coordinate of a size-1 axis to 0
    pos = A(0);
    grad = false;
  } else if (std::isnan(pos)) {
    pos = A(W - 1);
    grad = false;
  } else if (pos < A(0)) {
    pos = A(0);
    grad = false;
  } else if (pos > A(W - 1)) {
    pos = A(W - 1);
    grad = false;
  }
  const A x0f = std::floor(pos);
  const int64_t x0 = static_cast<int64_t>(x0f);
  return {x0, pos - x0f, x0 + 1 < W, grad};
}

}  // namespace ninet_kernels
