#pragma once
// The warp of I_{t-1} onto I_t that every network input of a frame pair is cut from: the
// chain's (pipeline/pipeline.cpp), the training and mining pairs' (pipeline/aligned_pairs.cpp)
// and the replay's that runs a classifier again (`airtrack eval retrack --classifier`), one
// function so that they all see the same pixels.

#include <opencv2/core.hpp>

namespace airtrack::pipeline {

/// I_{t-1} warped onto I_t through `prev_to_cur` (frame px of t-1 -> t; `size`: I_t's),
/// bilinear, 0 outside I_{t-1}.
cv::Mat warp_previous(const cv::Mat& prev, const cv::Matx33d& prev_to_cur, cv::Size size);

}  // namespace airtrack::pipeline
