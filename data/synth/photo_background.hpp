#pragma once
// Real photographs as the backgrounds of generated flights (GenerateConfig::background): what a
// user does with stills or intruder-free footage of their own sky. The pieces the generator
// composes, each testable by hand:
// - a photo is fitted to cover a canvas (scaled to cover, centre-cropped) and then treated as at
//   infinity, so each frame is the canvas warped by the camera's rotation homography, exactly
//   the homography the sidecar records;
// - the photo's own noise is estimated (Immerkaer 1996) and the sensor's read noise is topped up
//   to the flight's target instead of added on top, so a noisy photo does not end noisier than
//   the configured sensor;
// - an aircraft's gray level is taken from the background around it: darker than a bright
//   background, brighter than a dark one, by its contrast times the haze transmission of its
//   range.

#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace airtrack::data::synth {

/// The image files under `folder` (recursively; .png .jpg .jpeg .bmp .tif .tiff .webp .pgm,
/// any case), sorted by path so a seed always picks the same photo. An input Error naming
/// `field` and the folder when it does not exist or holds no image.
std::vector<std::filesystem::path> list_photos(const std::filesystem::path& folder,
                                               const std::string& field);

/// The photo at `path` as gray CV_8UC1, scaled (area averaging down, bicubic up) so that it
/// covers `size`, then centre-cropped to exactly `size`. An input Error naming the file when it
/// does not decode.
cv::Mat photo_canvas(const std::filesystem::path& path, cv::Size size);

/// The standard deviation of Gaussian noise in a gray image (any depth, values as levels), by
/// Immerkaer's estimator: sqrt(pi / 2) / (6 (W - 2) (H - 2)) x sum |I * N| with the 3x3 mask
/// N = [1 -2 1; -2 4 -2; 1 -2 1], which cancels any linear ramp. 0 for images under 3x3.
double estimate_noise_sigma(const cv::Mat& gray);

/// The read noise to add so that the total is `target` when the image already has `existing`:
/// sqrt(max(0, target^2 - existing^2)).
double topped_up_sigma(double target, double existing);

/// Mean gray level (0..255) of `clean16` (CV_16U, level x 256) in the ring around `box`: the
/// box grown by max(2 px, its larger side) on each side, clipped to the image, the box itself
/// left out (the whole grown box when the box covers all of it).
double local_background(const cv::Mat& clean16, const cv::Rect2d& box);

/// An object's gray level on a background of level `background`: darker when the background is
/// at least mid-gray (128), background x (1 - contrast x transmission); brighter otherwise,
/// background + contrast x transmission x (255 - background). `contrast` is the magnitude
/// (0..1), `transmission` the haze's at the object's range.
double composite_level(double background, double contrast, double transmission);

}  // namespace airtrack::data::synth
