// Python bindings of the fused sampling kernels (ninet.models.kernels).
#include <torch/extension.h>

#include <vector>

namespace ninet_kernels {
at::Tensor deform_columns(const at::Tensor& x, const at::Tensor& offset, const at::Tensor& mask, int64_t kh,
                          int64_t kw, int64_t dilation, at::ScalarType out_dtype);
std::vector<at::Tensor> deform_columns_backward(const at::Tensor& grad_columns, const at::Tensor& x,
                                                const at::Tensor& offset, const at::Tensor& mask, int64_t kh,
                                                int64_t kw, int64_t dilation);
at::Tensor propagate(const at::Tensor& d, const at::Tensor& conf, const at::Tensor& aff, const at::Tensor& off,
                     double floor);
std::vector<at::Tensor> propagate_backward(const at::Tensor& grad_out, const at::Tensor& d, const at::Tensor& conf,
                                           const at::Tensor& aff, const at::Tensor& off, double floor);
at::Tensor warp(const at::Tensor& right, const at::Tensor& disp);
std::vector<at::Tensor> warp_backward(const at::Tensor& grad_out, const at::Tensor& right, const at::Tensor& disp);
at::Tensor window(const at::Tensor& left, const at::Tensor& right, const at::Tensor& disp, int64_t radius);
std::vector<at::Tensor> window_backward(const at::Tensor& grad_out, const at::Tensor& left, const at::Tensor& right,
                                        const at::Tensor& disp, int64_t radius);
at::Tensor band_aggregate(const at::Tensor& cost, const at::Tensor& centre, double p1, double p2);
}  // namespace ninet_kernels

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.doc() = "ninet's fused CPU kernels for the sampling stages";
  m.def("deform_columns", &ninet_kernels::deform_columns, "DCNv2 columns: K bilinear taps x mask");
  m.def("deform_columns_backward", &ninet_kernels::deform_columns_backward);
  m.def("propagate", &ninet_kernels::propagate, "NDP sample-and-propagate, Eq. 4-6");
  m.def("propagate_backward", &ninet_kernels::propagate_backward);
  m.def("warp", &ninet_kernels::warp, "right-to-left warp by disparity, border padding");
  m.def("warp_backward", &ninet_kernels::warp_backward);
  m.def("window", &ninet_kernels::window, "the local cost window: K dot products with the warped right row");
  m.def("window_backward", &ninet_kernels::window_backward);
  m.def("band_aggregate", &ninet_kernels::band_aggregate, "the band match's four SGM paths, summed (Eq. B2)");
}
