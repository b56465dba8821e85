// Eq. B2's four scanline paths of the band match (ninet.models.band_sgm.semi_global_cost), summed, in C++.
#include <ATen/Parallel.h>
#include <torch/extension.h>

#include <algorithm>
#include <limits>
#include <vector>

#include "common.h"

namespace ninet_kernels {

// cost (B, K, H, W) float32, centre (B, H, W) int64 -> S (B, K, H, W) = the sum over the four paths of
// L_r(p, k) = C(p, k) + min(L_r(q, j), L_r(q, j -+ 1) + P1, min L_r(q) + P2) - min L_r(q), j = k + c(p) - c(q).
at::Tensor band_aggregate(const at::Tensor& cost_in, const at::Tensor& centre_in, double p1, double p2) {
  TORCH_CHECK(cost_in.dim() == 4 && cost_in.scalar_type() == at::kFloat, "band_aggregate: cost must be (B, K, H, W) float32");
  TORCH_CHECK(centre_in.dim() == 3 && centre_in.scalar_type() == at::kLong, "band_aggregate: centre must be (B, H, W) int64");
  const at::Tensor cost = cost_in.contiguous(), centre = centre_in.contiguous();
  const int64_t B = cost.size(0), K = cost.size(1), H = cost.size(2), W = cost.size(3), plane = H * W;
  TORCH_CHECK(centre.size(0) == B && centre.size(1) == H && centre.size(2) == W, "band_aggregate: centre must be (B, H, W)");
  at::Tensor out = at::zeros_like(cost);
  const float* C = cost.data_ptr<float>();
  const int64_t* c = centre.data_ptr<int64_t>();
  float* S = out.data_ptr<float>();
  const float P1 = static_cast<float>(p1), P2 = static_cast<float>(p2);
  for (int direction = 0; direction < 4; ++direction) {  // along x forward, backward; along y forward, backward
    const bool along_x = direction < 2, reverse = direction % 2 == 1;
    const int64_t per_image = along_x ? H : W, steps = along_x ? W : H, stride = along_x ? 1 : W;
    // one direction at a time: each pixel lies on one line of it, so the lines write disjoint pixels of S
    at::parallel_for(0, B * per_image, row_grain(steps * K), [&](int64_t begin, int64_t end) {
      std::vector<float> previous(K), current(K);
      for (int64_t line = begin; line < end; ++line) {
        const int64_t b = line / per_image, i = line % per_image;
        const int64_t first = along_x ? i * W : i;
        const float* Cb = C + b * K * plane;
        float* Sb = S + b * K * plane;
        const int64_t* cb = c + b * plane;
        int64_t previous_centre = 0;
        for (int64_t t = 0; t < steps; ++t) {
          const int64_t p = first + (reverse ? steps - 1 - t : t) * stride;
          const int64_t cp = cb[p];
          if (t == 0) {
            for (int64_t k = 0; k < K; ++k) current[k] = Cb[k * plane + p];
          } else {
            const float floor = *std::min_element(previous.begin(), previous.end());
            const int64_t delta = cp - previous_centre;
            for (int64_t k = 0; k < K; ++k) {
              const int64_t j = k + delta;
              float best = floor + P2;
              if (j >= 0 && j < K) best = std::min(best, previous[j]);
              if (j - 1 >= 0 && j - 1 < K) best = std::min(best, previous[j - 1] + P1);
              if (j + 1 >= 0 && j + 1 < K) best = std::min(best, previous[j + 1] + P1);
              current[k] = Cb[k * plane + p] + best - floor;
            }
          }
          for (int64_t k = 0; k < K; ++k) Sb[k * plane + p] += current[k];
          std::swap(previous, current);
          previous_centre = cp;
        }
      }
    });
  }
  return out;
}

}  // namespace ninet_kernels
