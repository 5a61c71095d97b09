// Real flights as generator backgrounds (data/synth/footage_background.hpp and the generator's
// footage flights): the fit and its boxes by hand, the rotation read from an affine against a
// known rotation, and on a generated "footage" dataset (whose true motion is known) that a
// footage flight keeps the source's labels through the fit, adds its own aircraft where none
// are, follows the source's motion in its sidecar, and leaves the footage's pixels alone
// elsewhere.
#include "data/synth/footage_background.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "data/aot.hpp"
#include "data/image.hpp"
#include "data/sidecar.hpp"
#include "data/synth/generator.hpp"

namespace airtrack::data::synth {
namespace {

namespace fs = std::filesystem;

TEST(FootageBackground, CoverFitAndItsBoxesByHand) {
  // 200x100 onto 100x40: scale max(0.5, 0.4) = 0.5 -> 100x50, rows 5..44 kept.
  const CoverFit fit = cover_fit({200, 100}, {100, 40});
  EXPECT_EQ(fit.scaled, cv::Size(100, 50));
  EXPECT_DOUBLE_EQ(fit.sx, 0.5);
  EXPECT_DOUBLE_EQ(fit.sy, 0.5);
  EXPECT_EQ(fit.offset, cv::Point(0, 5));
  const Box b = fit_box({20, 30, 10, 8}, fit, {100, 40});  // x 10, y 15 - 5, w 5, h 4
  EXPECT_DOUBLE_EQ(b.x, 10);
  EXPECT_DOUBLE_EQ(b.y, 10);
  EXPECT_DOUBLE_EQ(b.w, 5);
  EXPECT_DOUBLE_EQ(b.h, 4);
  // Half outside: x 95..105 -> 95..100; y -5..5 -> 0..5. Wholly cropped away: nothing left.
  const Box c = fit_box({190, 0, 20, 20}, fit, {100, 40});
  EXPECT_DOUBLE_EQ(c.x, 95);
  EXPECT_DOUBLE_EQ(c.w, 5);
  EXPECT_DOUBLE_EQ(c.y, 0);
  EXPECT_DOUBLE_EQ(c.h, 5);
  EXPECT_EQ(fit_box({10, 0, 10, 6}, fit, {100, 40}).h, 0);  // rows 0..3 of the scaled image
  // A column ramp: canvas (x, y) = mean of source columns 2x, 2x + 1 (area averaging).
  cv::Mat ramp(100, 200, CV_8U);
  for (int x = 0; x < 200; ++x) ramp.col(x).setTo(x);
  const cv::Mat m = apply_fit(ramp, fit, {100, 40});
  ASSERT_EQ(m.size(), cv::Size(100, 40));
  EXPECT_NEAR(m.at<std::uint8_t>(0, 10), 20.5, 0.51);
  EXPECT_NEAR(m.at<std::uint8_t>(39, 99), 198.5, 0.51);
}

TEST(FootageBackground, TheRotationOfAnAffineIsTheCamerasOwn) {
  // A pan of 0.5 deg, a tilt of -0.3 deg and a roll of 0.2 deg seen by a 640x512, 37 deg camera;
  // its exact homography K R K^-1 fitted by an affine over the image (what LK + RANSAC gives),
  // then read back as a rotation. The rotation nearest K^-1 A K would miss by ~0.28 deg.
  const double f = 956.379, d = M_PI / 180;
  const cv::Matx33d K(f, 0, 319.5, 0, f, 255.5, 0, 0, 1);
  auto rx = [](double a) {
    return cv::Matx33d(1, 0, 0, 0, std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a));
  };
  auto ry = [](double a) {
    return cv::Matx33d(std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a));
  };
  auto rz = [](double a) {
    return cv::Matx33d(std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1);
  };
  const cv::Matx33d R = ry(0.5 * d) * rx(-0.3 * d) * rz(0.2 * d);
  const cv::Matx33d H = K * R * K.inv();
  std::vector<cv::Point2f> from, to;
  for (int i = 0; i <= 20; ++i)
    for (int j = 0; j <= 20; ++j) {
      const cv::Vec3d p(640.0 * i / 20, 512.0 * j / 20, 1), q = H * p;
      from.emplace_back(float(p[0]), float(p[1]));
      to.emplace_back(float(q[0] / q[2]), float(q[1] / q[2]));
    }
  const cv::Mat a = cv::estimateAffine2D(from, to, cv::noArray(), cv::LMEDS);
  ASSERT_FALSE(a.empty());
  const cv::Matx33d est = rotation_of_affine(cv::Matx23d(a), K, {640, 512});
  EXPECT_NEAR(cv::determinant(est), 1.0, 1e-9);
  const cv::Matx33d delta = est.t() * R;
  const double trace = delta(0, 0) + delta(1, 1) + delta(2, 2);
  const double angle = std::acos(std::clamp((trace - 1) / 2, -1.0, 1.0));
  EXPECT_LT(angle / d, 0.005);  // within 0.005 deg of the truth (0.62 deg of rotation)
}

class FootageFlights : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("airtrack_footage_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    // The "footage": one procedural flight of 16 frames at 384x320 with its own two labelled
    // aircraft, and its true motion in its sidecar.
    GenerateConfig src = base(384, 320, 16);
    src.seed = 5;
    src.intruders.min_per_flight = src.intruders.max_per_flight = 2;
    src.ownship.period_min_s = 6, src.ownship.period_max_s = 8;  // turns of ~1-3 px a frame
    src.ownship.jitter_deg = 0.05;
    generate_dataset(src, dir_ / "footage", false);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }

  static GenerateConfig base(int w, int h, int frames) {
    GenerateConfig c;
    c.flights = 1;
    c.frames_per_flight = frames;
    c.camera = {w, h, 37.0};
    c.intruders.min_range_m = 300, c.intruders.max_range_m = 600;
    c.distractors.birds_per_flight = 0;
    c.distractors.hot_pixels_per_mp = c.distractors.dead_pixels_per_mp = 0;
    c.distractors.lens_dust_per_flight = c.distractors.glare_probability = 0;
    c.noise.read_sigma_min = c.noise.read_sigma_max = 1;
    c.noise.shot_gain = 0;
    c.output.threads = 2;
    return c;
  }
  /// Footage flights at half the footage's size (the fit: x 0.5, no crop).
  static GenerateConfig footage_config() {
    GenerateConfig c = base(192, 160, 12);
    c.seed = 11;
    c.flights = 2;
    c.intruders.min_per_flight = c.intruders.max_per_flight = 3;
    c.background.footage = (dir_ / "footage").string();
    return c;
  }

  static fs::path dir_;
};

fs::path FootageFlights::dir_;

TEST_F(FootageFlights, KeepTheSourceLabelsAddTheirOwnAndFollowTheSourceMotion) {
  generate_dataset(footage_config(), dir_ / "out", false);
  const Dataset src = read_aot(dir_ / "footage");
  const Dataset out = read_aot(dir_ / "out");
  ASSERT_EQ(src.flights.size(), 1u);
  ASSERT_EQ(out.flights.size(), 2u);
  const Flight& sf = src.flights[0];
  const FlightTruth st = read_sidecar(sidecar_path(dir_ / "footage", sf.id));
  int source_labels = 0, own_labels = 0;
  std::vector<double> errors, sky_errors, motion;
  for (const Flight& f : out.flights) {
    const FlightTruth t = read_sidecar(sidecar_path(dir_ / "out", f.id));
    const std::string prefix = "footage:" + sf.id + "@";
    ASSERT_EQ(t.background.rfind(prefix, 0), 0u) << t.background;
    const int start = std::stoi(t.background.substr(prefix.size()));
    ASSERT_GE(start, 0);
    ASSERT_LE(start, 4);  // 16 frames of footage, 12 a flight
    ASSERT_EQ(f.frames.size(), 12u);
    for (int k = 0; k < 12; ++k) {
      const Frame& fr = f.frames[std::size_t(k)];
      const Frame& sfr = sf.frames[std::size_t(start + k)];
      // Every source label, at half its box (x 0.5, no crop), same id, class and range.
      for (const Object& so : sfr.objects) {
        const auto it = std::find_if(fr.objects.begin(), fr.objects.end(),
                                     [&](const Object& o) { return o.id == so.id; });
        ASSERT_NE(it, fr.objects.end()) << so.id << " lost in frame " << k;
        EXPECT_EQ(it->cls, so.cls);
        EXPECT_FLOAT_EQ(it->range_m, so.range_m);
        EXPECT_NEAR(it->box.x, so.box.x * 0.5, 0.0051);  // groundtruth.json: 0.01 px
        EXPECT_NEAR(it->box.y, so.box.y * 0.5, 0.0051);
        EXPECT_NEAR(it->box.w, std::min(so.box.right() * 0.5, 192.0) - so.box.x * 0.5, 0.011);
        ++source_labels;
      }
      // The rest are the flight's own, named apart, clear of the source's boxes.
      for (const Object& o : fr.objects) {
        if (o.id.rfind("Synth", 0) != 0) continue;
        ++own_labels;
        for (const Object& so : sfr.objects) {
          const cv::Rect2d a(so.box.x * 0.5 - 2, so.box.y * 0.5 - 2, so.box.w * 0.5 + 4,
                             so.box.h * 0.5 + 4);
          EXPECT_LE((a & cv::Rect2d(o.box.x, o.box.y, o.box.w, o.box.h)).area(), 0.0);
        }
      }
      EXPECT_EQ(int(fr.objects.size()),
                int(sfr.objects.size()) +
                    int(std::count_if(fr.objects.begin(), fr.objects.end(), [](const Object& o) {
                      return o.id.rfind("Synth", 0) == 0;
                    })));
      if (k == 0) continue;
      // The sidecar's motion against the footage's true motion through the fit, S H S^-1 with
      // S = diag(0.5, 0.5, 1), mean over an inner 9x9 grid: the ground homography (what aligns
      // the background) and the sky's rotation.
      const cv::Matx33d S(0.5, 0, 0, 0, 0.5, 0, 0, 0, 1);
      const FrameTruth& a = t.frames[std::size_t(k)];
      const FrameTruth& b = st.frames[std::size_t(start + k)];
      const cv::Matx33d ground = S * b.homography * S.inv(), sky = S * b.homography_sky * S.inv();
      double e = 0, es = 0, m = 0;
      for (int i = 0; i < 9; ++i)
        for (int j = 0; j < 9; ++j) {
          const cv::Vec3d p(192 * (0.1 + 0.1 * i), 160 * (0.1 + 0.1 * j), 1);
          auto px = [&](const cv::Matx33d& h) {
            const cv::Vec3d q = h * p;
            return cv::Point2d(q[0] / q[2], q[1] / q[2]);
          };
          e += cv::norm(px(a.homography) - px(ground)) / 81;
          es += cv::norm(px(a.homography_sky) - px(sky)) / 81;
          m += cv::norm(px(ground) - cv::Point2d(p[0], p[1])) / 81;
        }
      errors.push_back(e), sky_errors.push_back(es), motion.push_back(m);
    }
  }
  EXPECT_GT(source_labels, 20);
  EXPECT_GT(own_labels, 10);
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + long(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  EXPECT_GT(median(motion), 0.6) << "the footage hardly moves: the check would be empty";
  EXPECT_LT(median(errors), 0.3);  // measured 0.15 px (ground) and 0.05 px (sky), motion 0.93
  EXPECT_LT(median(sky_errors), 0.15);
}

TEST_F(FootageFlights, LeaveTheFootagePixelsAloneAwayFromWhatTheyAdd) {
  GenerateConfig c = footage_config();
  c.flights = 1;
  generate_dataset(c, dir_ / "pixels", false);
  const Dataset src = read_aot(dir_ / "footage");
  const Dataset out = read_aot(dir_ / "pixels");
  const FlightTruth t = read_sidecar(sidecar_path(dir_ / "pixels", out.flights[0].id));
  const int start = std::stoi(t.background.substr(t.background.find('@') + 1));
  double sum = 0;
  std::int64_t n = 0;
  for (int k = 0; k < 12; k += 5) {
    const cv::Mat mine = read_gray_image(out.flights[0].image_path(out.flights[0].frames[k]));
    const cv::Mat raw =
        read_gray_image(src.flights[0].image_path(src.flights[0].frames[start + k]));
    cv::Mat fitted;
    cv::resize(raw, fitted, {192, 160}, 0, 0, cv::INTER_AREA);
    cv::Mat mask(160, 192, CV_8U, cv::Scalar(1));
    for (const ObjectTruth& o : t.frames[std::size_t(k)].objects)
      cv::rectangle(mask, cv::Rect2d(o.box.x - 3, o.box.y - 3, o.box.w + 6, o.box.h + 6),
                    cv::Scalar(0), cv::FILLED);
    cv::Mat diff;
    cv::absdiff(mine, fitted, diff);
    sum += cv::sum(diff.mul(mask))[0];
    n += cv::countNonZero(mask);
  }
  // The footage's own noise (about 0.5 after the 2x2 average) is topped up to the read noise
  // of 1 level: the added noise is under 1 level, its mean absolute value under 0.8 (0.8 sigma).
  EXPECT_LT(sum / double(n), 0.8);
}

TEST_F(FootageFlights, BadFootageIsAClearErrorAndNeverOverwritten) {
  GenerateConfig c = footage_config();
  c.frames_per_flight = 17;  // longer than any footage flight
  try {
    generate_dataset(c, dir_ / "long", false);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find("background.footage"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("17 frames"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir_ / "long"));
  // Into the footage's own folder: refused, the footage intact.
  c = footage_config();
  EXPECT_THROW(generate_dataset(c, dir_ / "footage", true), Error);
  EXPECT_EQ(read_aot(dir_ / "footage").flights[0].frames.size(), 16u);
}

}  // namespace
}  // namespace airtrack::data::synth
