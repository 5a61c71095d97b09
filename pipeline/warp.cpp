#include "pipeline/warp.hpp"

#include <opencv2/imgproc.hpp>

namespace airtrack::pipeline {

cv::Mat warp_previous(const cv::Mat& prev, const cv::Matx33d& prev_to_cur, cv::Size size) {
  cv::Mat warped;
  cv::warpPerspective(prev, warped, prev_to_cur, size, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  return warped;
}

}  // namespace airtrack::pipeline
