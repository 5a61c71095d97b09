// Real photographs as generator backgrounds (data/synth/photo_background.hpp and the generator's
// photo flights): the fit, the noise estimate and top-up, the composite level, and on a tiny
// generated flight that the aircraft sits where its label says with the level the config asks
// for, and that the sidecar's homographies reproduce the photo's motion.
#include "data/synth/photo_background.hpp"

#include <cmath>
#include <fstream>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/aot.hpp"
#include "data/sidecar.hpp"
#include "data/synth/generator.hpp"

namespace airtrack::data::synth {
namespace {

namespace fs = std::filesystem;

class PhotoBackground : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("airtrack_photo_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "photos");
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path write_photo(const std::string& name, const cv::Mat& m) {
    const fs::path p = dir_ / "photos" / name;
    EXPECT_TRUE(cv::imwrite(p.string(), m));
    return p;
  }

  /// One flight of `frames` frames at 160x128 on the photos folder, sensor noise off (read noise
  /// `read_sigma`), no PSF or motion blur, no distractors, one airplane of contrast 0.5 at
  /// 120-150 m.
  GenerateConfig config(int frames, double read_sigma = 0) const {
    GenerateConfig c;
    c.seed = 3;
    c.flights = 1;
    c.frames_per_flight = frames;
    c.camera = {160, 128, 37.0};
    c.intruders.min_per_flight = c.intruders.max_per_flight = 1;
    c.intruders.airplane_weight = 1, c.intruders.helicopter_weight = 0;
    c.intruders.drone_weight = 0;
    c.intruders.min_range_m = 120, c.intruders.max_range_m = 150;
    c.intruders.min_contrast = c.intruders.max_contrast = 0.5;
    c.distractors.birds_per_flight = 0;
    c.distractors.hot_pixels_per_mp = c.distractors.dead_pixels_per_mp = 0;
    c.distractors.ground_objects_per_flight = c.distractors.cloud_wisps_per_flight = 0;
    c.distractors.lens_dust_per_flight = c.distractors.glare_probability = 0;
    c.noise.read_sigma_min = c.noise.read_sigma_max = read_sigma;
    c.noise.shot_gain = 0;
    c.noise.vignetting = 0;
    c.noise.psf_sigma_px = 0;
    c.noise.exposure_ms = 0;
    c.background.photos = (dir_ / "photos").string();
    c.output.threads = 2;
    return c;
  }

  fs::path dir_;
};

TEST_F(PhotoBackground, FitCoversAndCentreCrops) {
  // 40x20, left half 0, right half 255, into 20x20: scale max(20/40, 20/20) = 1, so no resampling;
  // the crop is columns 10..29: ten 0s, then ten 255s.
  cv::Mat photo(20, 40, CV_8U, cv::Scalar(0));
  photo(cv::Rect(20, 0, 20, 20)) = 255;
  const cv::Mat c = photo_canvas(write_photo("halves.png", photo), {20, 20});
  ASSERT_EQ(c.size(), cv::Size(20, 20));
  EXPECT_EQ(c.at<std::uint8_t>(5, 0), 0);
  EXPECT_EQ(c.at<std::uint8_t>(5, 9), 0);
  EXPECT_EQ(c.at<std::uint8_t>(5, 10), 255);
  EXPECT_EQ(c.at<std::uint8_t>(5, 19), 255);
  // Upscaled to cover: 10x10 into 30x20 scales by 3 to 30x30 and keeps the middle 20 rows.
  const cv::Mat up = photo_canvas(write_photo("small.png", cv::Mat(10, 10, CV_8U, 77)), {30, 20});
  EXPECT_EQ(up.size(), cv::Size(30, 20));
  EXPECT_EQ(up.at<std::uint8_t>(10, 15), 77);
  EXPECT_THROW(photo_canvas(dir_ / "photos" / "missing.png", {20, 20}), Error);
  EXPECT_THROW(list_photos(dir_ / "nothing", "background.photos"), Error);
  fs::create_directories(dir_ / "empty");
  try {
    list_photos(dir_ / "empty", "background.photos");
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("background.photos: " + (dir_ / "empty").string() +
                                         " holds no image"),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(list_photos(dir_ / "photos", "p").size(), 2u);  // halves.png, small.png, sorted
  EXPECT_EQ(list_photos(dir_ / "photos", "p")[0].filename(), "halves.png");
}

TEST_F(PhotoBackground, NoiseEstimateAndTopUp) {
  // A ramp has no noise: the mask cancels it exactly.
  cv::Mat ramp(64, 64, CV_64F);
  for (int y = 0; y < 64; ++y)
    for (int x = 0; x < 64; ++x) ramp.at<double>(y, x) = 2.0 * x + 0.5 * y;
  EXPECT_NEAR(estimate_noise_sigma(ramp), 0.0, 1e-9);
  // Gaussian noise of sigma 5 on a flat 100: estimated within 3 % on 256x256.
  cv::Mat noisy(256, 256, CV_64F);
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0, 5);
  for (int y = 0; y < 256; ++y)
    for (int x = 0; x < 256; ++x) noisy.at<double>(y, x) = 100 + n(rng);
  EXPECT_NEAR(estimate_noise_sigma(noisy), 5.0, 0.15);
  // 5 wanted over 3 there: add 4 (3-4-5); nothing when the photo is already noisier.
  EXPECT_DOUBLE_EQ(topped_up_sigma(5, 3), 4);
  EXPECT_DOUBLE_EQ(topped_up_sigma(2, 3), 0);
}

TEST_F(PhotoBackground, LevelIsTakenFromTheLocalBackground) {
  // Darker on bright: 200 x (1 - 0.5 x 0.8) = 120; brighter on dark: 40 + 0.4 x 215 = 126.
  EXPECT_DOUBLE_EQ(composite_level(200, 0.5, 0.8), 120);
  EXPECT_DOUBLE_EQ(composite_level(40, 0.5, 0.8), 126);
  EXPECT_DOUBLE_EQ(composite_level(128, 0.5, 1.0), 64);  // mid-gray counts as bright
  // The ring around a box: 20x20 at 100 with the 4x4 box at (8, 8) painted 250 (left out) and
  // the image's right half at 180: the ring (box grown by 4 px: x 4..16, y 4..16) is all in
  // the left half, so 100.
  cv::Mat img(20, 40, CV_16U, cv::Scalar(100 * 256));
  img(cv::Rect(20, 0, 20, 20)) = 180 * 256;
  img(cv::Rect(8, 8, 4, 4)) = 250 * 256;
  EXPECT_NEAR(local_background(img, {8, 8, 3.5, 3.5}), 100.0, 1e-9);
}

/// The generated flight on a bright textured photo: labels, levels and motion.
TEST_F(PhotoBackground, AircraftIsCompositedWhereItsLabelSaysAndTheHomographiesMoveThePhoto) {
  // A smooth texture (blurred random blobs, 150-230: bright everywhere).
  cv::Mat photo(400, 500, CV_8U);
  cv::randu(photo, 0, 256);
  cv::GaussianBlur(photo, photo, {0, 0}, 6);
  cv::normalize(photo, photo, 150, 230, cv::NORM_MINMAX);
  write_photo("sky.png", photo);
  const fs::path out = dir_ / "data";
  const GenerateSummary s = generate_dataset(config(8), out, false);
  ASSERT_EQ(s.frames, 8);
  const Dataset d = read_aot(out);
  ASSERT_EQ(d.flights.size(), 1u);
  const Flight& f = d.flights[0];
  const FlightTruth truth = read_sidecar(sidecar_path(f));
  EXPECT_EQ(truth.background, "photo:sky.png");

  int checked = 0;
  for (std::size_t k = 0; k < f.frames.size(); ++k) {
    const cv::Mat img = cv::imread(f.image_path(f.frames[k]).string(), cv::IMREAD_GRAYSCALE);
    ASSERT_EQ(img.size(), cv::Size(160, 128));
    const FrameTruth& ft = truth.frames[k];
    EXPECT_EQ(ft.homography, ft.homography_sky);  // a photo is at infinity
    for (const ObjectTruth& o : ft.objects) {
      if (!o.labelled) continue;
      EXPECT_EQ(o.horizon, Horizon::kUnclear);
      // Every pixel the aircraft darkened lies inside its label (1 px of rounding allowed),
      // and the darkest is the full-coverage level: the local background (the ring around the
      // box in the clean frame, bright here) x (1 - 0.5 T(range)).
      const cv::Rect box(int(std::floor(o.box.x)), int(std::floor(o.box.y)),
                         int(std::ceil(o.box.w)) + 1, int(std::ceil(o.box.h)) + 1);
      const cv::Rect inside = box & cv::Rect(0, 0, img.cols, img.rows);
      cv::Mat blurred;
      cv::GaussianBlur(img, blurred, {0, 0}, 6);  // the texture without the aircraft, roughly
      double darkest = 255;
      int dark_outside = 0;
      for (int y = 0; y < img.rows; ++y)
        for (int x = 0; x < img.cols; ++x) {
          const bool dark = img.at<std::uint8_t>(y, x) + 40 < blurred.at<std::uint8_t>(y, x);
          const bool in = (inside + cv::Size(2, 2) - cv::Point(1, 1)).contains({x, y});
          if (dark && !in) ++dark_outside;
          if (inside.contains({x, y}))
            darkest = std::min(darkest, double(img.at<std::uint8_t>(y, x)));
        }
      EXPECT_EQ(dark_outside, 0) << "frame " << k;
      const double t = std::exp(-3.912 * o.range_m / truth.visibility_m);
      // The background there is 150-230: full coverage gives 0.5 T of it off.
      EXPECT_LE(darkest, 230 * (1 - 0.5 * t) + 1) << "frame " << k;
      EXPECT_GE(darkest, 150 * (1 - 0.5 * t) - 1) << "frame " << k;
      // Physical size: a 9-18 m span at this range spans fx x span / range pixels at most.
      const double fx = truth.fx;
      EXPECT_LE(std::max(o.box.w, o.box.h), fx * 18 / o.range_m + 1);
      EXPECT_GE(std::max(o.box.w, o.box.h), fx * 9 / o.range_m * 0.3);
      ++checked;
    }
  }
  EXPECT_GT(checked, 0);
}

TEST_F(PhotoBackground, SidecarHomographiesReproduceThePhotosMotion) {
  cv::Mat photo(400, 500, CV_8U);
  cv::randu(photo, 0, 256);
  cv::GaussianBlur(photo, photo, {0, 0}, 5);
  cv::normalize(photo, photo, 30, 220, cv::NORM_MINMAX);
  write_photo("texture.png", photo);
  GenerateConfig c = config(6);
  c.intruders.min_per_flight = c.intruders.max_per_flight = 0;
  c.ownship.jitter_deg = 0.3;  // frame-to-frame shifts of about a pixel and more
  const fs::path out = dir_ / "motion";
  generate_dataset(c, out, false);
  const Dataset d = read_aot(out);
  const Flight& f = d.flights[0];
  const FlightTruth truth = read_sidecar(sidecar_path(f));
  for (std::size_t k = 1; k < f.frames.size(); ++k) {
    const cv::Mat prev = cv::imread(f.image_path(f.frames[k - 1]).string(), cv::IMREAD_GRAYSCALE);
    const cv::Mat cur = cv::imread(f.image_path(f.frames[k]).string(), cv::IMREAD_GRAYSCALE);
    cv::Mat warped;
    cv::warpPerspective(prev, warped, cv::Mat(truth.frames[k].homography), cur.size(),
                        cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
    const cv::Rect inner(12, 12, cur.cols - 24, cur.rows - 24);
    cv::Mat a, b, p;
    warped(inner).convertTo(a, CV_64F);
    cur(inner).convertTo(b, CV_64F);
    prev(inner).convertTo(p, CV_64F);
    // Aligned by the sidecar, what is left is under 0.05 px (measured: 0.02 at most; the grey
    // levels differ by resampling only); unaligned, the photo moved by about a pixel or more.
    const cv::Point2d residual = cv::phaseCorrelate(a, b), raw = cv::phaseCorrelate(p, b);
    EXPECT_LT(std::hypot(residual.x, residual.y), 0.05) << "frame " << k;
    EXPECT_GT(std::hypot(raw.x, raw.y), 0.5) << "frame " << k;
    cv::Mat err;
    cv::absdiff(warped(inner), cur(inner), err);
    EXPECT_LT(cv::mean(err)[0], 2.0) << "frame " << k;
  }
}

TEST_F(PhotoBackground, APhotoThatDoesNotDecodeStopsGenerateBeforeItWritesAnything) {
  std::ofstream(dir_ / "photos" / "broken.jpg") << "not a jpeg";
  const fs::path out = dir_ / "never";
  try {
    generate_dataset(config(2), out, false);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "background photo " +
                                         (dir_ / "photos" / "broken.jpg").string() +
                                         ": cannot decode it as an image");
  }
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(PhotoBackground, ReadNoiseIsToppedUpToTheTargetOverThePhotosOwn) {
  // A flat photo with noise of sigma 6, at the canvas's scale or near it; target 8.
  cv::Mat photo(200, 250, CV_8U);
  cv::randn(photo, 120, 6);
  write_photo("noisy.png", photo);
  GenerateConfig c = config(2, 8.0);
  c.intruders.min_per_flight = c.intruders.max_per_flight = 0;
  c.ownship.yaw_amplitude_deg = c.ownship.pitch_amplitude_deg = 0;
  c.ownship.roll_amplitude_deg = 0;
  c.ownship.jitter_deg = 0;
  const fs::path out = dir_ / "noise";
  generate_dataset(c, out, false);
  const Dataset d = read_aot(out);
  const cv::Mat img =
      cv::imread(d.flights[0].image_path(d.flights[0].frames[1]).string(), cv::IMREAD_GRAYSCALE);
  // Topped up: 8 (+ quantisation); added on top it would be sqrt(64 + what the photo kept).
  EXPECT_NEAR(estimate_noise_sigma(img), 8.0, 0.5);
}

}  // namespace
}  // namespace airtrack::data::synth
