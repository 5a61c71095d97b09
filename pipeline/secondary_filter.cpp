#include "pipeline/secondary_filter.hpp"

#include <torch/torch.h>

namespace airtrack::pipeline {

std::vector<cv::Mat> cls_channels(const cv::Mat& cur, const cv::Mat& prev,
                                  const cv::Matx33d& prev_to_cur, const cv::Rect2d& window,
                                  int size, int frames) {
  TORCH_CHECK(frames == 1 || frames == 2, "cls_channels: frames must be 1 or 2, got ", frames);
  std::vector<cv::Mat> channels{data::cut_window(cur, window, size)};
  if (frames == 2) channels.push_back(data::cut_window(prev, window, size, prev_to_cur));
  return channels;
}

torch::Tensor crops_tensor(const std::vector<std::vector<cv::Mat>>& samples) {
  if (samples.empty()) return torch::empty({0, 0, 0, 0}, torch::kFloat);
  const std::size_t c = samples.front().size();
  TORCH_CHECK(c > 0, "crops_tensor: a sample without channels");
  const int h = samples.front().front().rows, w = samples.front().front().cols;
  torch::Tensor t =
      torch::empty({std::int64_t(samples.size()), std::int64_t(c), h, w}, torch::kFloat);
  float* data = t.data_ptr<float>();
  for (std::size_t i = 0; i < samples.size(); ++i) {
    TORCH_CHECK(samples[i].size() == c, "crops_tensor: sample ", i, " has ", samples[i].size(),
                " channels, sample 0 has ", c);
    for (std::size_t k = 0; k < c; ++k) {
      const cv::Mat& m = samples[i][k];
      TORCH_CHECK(m.type() == CV_8UC1 && m.rows == h && m.cols == w, "crops_tensor: sample ", i,
                  " channel ", k, " is not CV_8UC1 ", w, "x", h);
      cv::Mat plane(h, w, CV_32FC1, data + (i * c + k) * std::size_t(h) * std::size_t(w));
      m.convertTo(plane, CV_32F, 1.0 / 255.0);
    }
  }
  return t;
}

SecondaryFilter::SecondaryFilter(LogitsFn logits, data::ClsCropParams crops, int frames,
                                 double threshold, const models::Inference& inference)
    : logits_(std::move(logits)),
      crops_(crops),
      frames_(frames),
      threshold_(threshold),
      inference_(inference) {
  TORCH_CHECK(logits_, "SecondaryFilter: no network");
  TORCH_CHECK(frames == 1 || frames == 2, "SecondaryFilter: frames must be 1 or 2, got ", frames);
  TORCH_CHECK(threshold >= 0 && threshold <= 1,
              "SecondaryFilter: threshold must be in [0, 1], got ", threshold);
}

SecondaryFilter::SecondaryFilter(models::SecondaryClassifier net, data::ClsCropParams crops,
                                 int frames, double threshold, const models::Inference& inference)
    : SecondaryFilter(
          [net](const torch::Tensor& x) mutable {
            net->eval();
            return net->forward(x);
          },
          crops, frames, threshold, inference) {
  TORCH_CHECK(net->options.trunk.in_channels == frames, "SecondaryFilter: the network takes ",
              net->options.trunk.in_channels, " channels, frames is ", frames);
  models::prepare(*net, inference_);
}

std::vector<float> SecondaryFilter::scores(const cv::Mat& cur, const cv::Mat& warped,
                                           const std::vector<Detection>& dets) {
  if (dets.empty()) return {};
  TORCH_CHECK(cur.type() == CV_8UC1, "SecondaryFilter: I_t must be CV_8UC1");
  if (frames_ == 2)
    TORCH_CHECK(warped.type() == CV_8UC1 && warped.size() == cur.size(),
                "SecondaryFilter: the warped I_{t-1} must be CV_8UC1 of I_t's size ", cur.cols, "x",
                cur.rows, ", got ", warped.cols, "x", warped.rows);
  std::vector<std::vector<cv::Mat>> samples;
  samples.reserve(dets.size());
  for (const Detection& d : dets)
    samples.push_back(cls_channels(cur, warped, cv::Matx33d::eye(), data::cls_window(d.box, crops_),
                                   crops_.size, frames_));
  const torch::Tensor logits = models::infer(inference_, logits_, crops_tensor(samples));
  const torch::Tensor p = torch::sigmoid(logits).to(torch::kCPU).contiguous();
  const float* v = p.data_ptr<float>();
  return std::vector<float>(v, v + p.numel());
}

std::vector<Detection> SecondaryFilter::filter(const cv::Mat& cur, const cv::Mat& warped,
                                               const std::vector<Detection>& dets) {
  const std::vector<float> p = scores(cur, warped, dets);
  std::vector<Detection> kept;
  for (std::size_t i = 0; i < dets.size(); ++i)
    if (double(p[i]) >= threshold_) kept.push_back(dets[i]);
  return kept;
}

}  // namespace airtrack::pipeline
