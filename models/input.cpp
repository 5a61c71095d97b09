#include "models/input.hpp"

#include <string>

#include <torch/torch.h>

#include "core/error.hpp"

namespace airtrack::models {

torch::Tensor pair_tensor(const std::vector<std::pair<cv::Mat, cv::Mat>>& pairs) {
  const int h = pairs.front().first.rows, w = pairs.front().first.cols;
  torch::Tensor t = torch::empty({std::int64_t(pairs.size()), 2, h, w}, torch::kFloat);
  float* data = t.data_ptr<float>();
  for (std::size_t i = 0; i < pairs.size(); ++i)
    for (int c = 0; c < 2; ++c) {
      const cv::Mat& m = c == 0 ? pairs[i].first : pairs[i].second;
      CV_Assert(m.type() == CV_8UC1 && m.rows == h && m.cols == w);
      cv::Mat plane(h, w, CV_32FC1, data + (i * 2 + std::size_t(c)) * std::size_t(h) * w);
      m.convertTo(plane, CV_32F, 1.0 / 255.0);
    }
  return t;
}

}  // namespace airtrack::models
